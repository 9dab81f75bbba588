#include "qwm/torchscript_export.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "envs/pixel_tasks.h"
#include "models/atomic_file.h"
#include "search/adapters.h"
#include "qwm/pixel_trainer.h"
#include "qwm/qwm_policy.h"
#include "qwm/trainer.h"

namespace qwm {
namespace {

// The methods a QWM run's archive adds for the search (attribute search_methods).
const std::vector<std::string>& search_method_names() {
  static const std::vector<std::string> names{"world_model", "critic"};
  return names;
}

std::string activation_source(models::Activation activation, const std::string& x) {
  switch (activation) {
    case models::Activation::ReLU: return fmt::format("torch.relu({})", x);
    case models::Activation::SiLU: return fmt::format("torch.silu({})", x);
    case models::Activation::GELU: return fmt::format("torch.gelu({})", x);
    case models::Activation::Tanh: return fmt::format("torch.tanh({})", x);
    case models::Activation::Mish: return fmt::format("torch.mish({})", x);
  }
  throw std::invalid_argument("invalid Activation enum value");
}

torch::Tensor named_parameter(torch::nn::Module& module, const std::string& name) {
  const auto parameters = module.named_parameters(/*recurse=*/true);
  if (!parameters.contains(name))
    throw std::logic_error(fmt::format("export: module {} has no parameter '{}'", module.name(), name));
  return parameters[name];
}

template <typename Impl>
Impl& named_child(torch::nn::Module& module, const std::string& name) {
  for (const auto& child : module.named_children())
    if (child.key() == name)
      if (auto impl = std::dynamic_pointer_cast<Impl>(child.value())) return *impl;
  throw std::logic_error(fmt::format("export: module {} has no child '{}'", module.name(), name));
}

}  // namespace

TorchScriptWriter::TorchScriptWriter(const std::string& class_name) : module_("__torch__.qwm." + class_name) {}

std::string TorchScriptWriter::add_tensor(const std::string& name, const torch::Tensor& value) {
  module_.register_parameter(name, value.detach().to(torch::kCPU, torch::kFloat32).clone().contiguous(), /*is_buffer=*/false);
  return "self." + name;
}

std::string TorchScriptWriter::linear(const std::string& prefix, const torch::nn::LinearImpl& layer, const std::string& x) {
  const auto weight_t = add_tensor(prefix + "_weight_t", layer.weight.t());  // stored [in, out]
  const auto bias = add_tensor(prefix + "_bias", layer.bias);
  return fmt::format("torch.matmul({}, {}) + {}", x, weight_t, bias);
}

void TorchScriptWriter::add_mlp(const std::string& name, models::MLPImpl& mlp) {
  std::string body;
  const auto& linears = mlp.linears();
  for (size_t i = 0; i < linears.size(); ++i) {
    body += fmt::format("    x = {}\n", linear(fmt::format("{}_linear{}", name, i), *linears[i], "x"));
    if (i + 1 == linears.size()) break;
    if (mlp.options().layer_norm) {
      auto& norm = *mlp.norms()[i];
      body += fmt::format("    x = torch.layer_norm(x, [{}], {}, {}, {})\n", linears[i]->options.out_features(),
                          add_tensor(fmt::format("{}_norm{}_weight", name, i), norm.weight),
                          add_tensor(fmt::format("{}_norm{}_bias", name, i), norm.bias), norm.options.eps());
    }
    body += fmt::format("    x = {}\n", activation_source(mlp.options().activation, "x"));
  }
  add_method(fmt::format("def {}(self, x: Tensor) -> Tensor:\n{}    return x\n", name, body));
}

void TorchScriptWriter::add_stacked_mlp(const std::string& name, models::StackedMLPImpl& network) {
  const auto& options = network.options();
  std::string body = fmt::format("    h = x.unsqueeze(0).expand([{}, x.size(0), x.size(1)])\n", options.ensemble_size);
  const size_t layers = options.hidden_sizes.size() + 1;
  for (size_t l = 0; l < layers; ++l) {
    const auto weight = add_tensor(fmt::format("{}_weight{}", name, l), named_parameter(network, fmt::format("weight_{}", l)));
    const auto bias = add_tensor(fmt::format("{}_bias{}", name, l), named_parameter(network, fmt::format("bias_{}", l)));
    body += fmt::format("    h = torch.baddbmm({}, h, {})\n", bias, weight);
    if (l + 1 == layers) break;
    if (options.layer_norm) {
      const auto gain = add_tensor(fmt::format("{}_norm_weight{}", name, l), named_parameter(network, fmt::format("norm_weight_{}", l)));
      const auto shift = add_tensor(fmt::format("{}_norm_bias{}", name, l), named_parameter(network, fmt::format("norm_bias_{}", l)));
      body += fmt::format("    h = torch.addcmul({}, torch.layer_norm(h, [{}]), {})\n", shift, options.hidden_sizes[l], gain);
    }
    body += fmt::format("    h = {}\n", activation_source(options.activation, "h"));
  }
  add_method(fmt::format("def {}(self, x: Tensor) -> Tensor:\n{}    return h\n", name, body));
}

void TorchScriptWriter::add_critic(const std::string& name, models::CriticEnsembleImpl& critic,
                                   CriticReduction reduction) {
  add_stacked_mlp(name + "_network", *critic.network());
  const char* reduce = reduction == CriticReduction::Mean ? "q.mean(0)" : "torch.amin(q, 0)";
  add_method(fmt::format(R"(def {0}(self, s: Tensor, a: Tensor) -> Tensor:
    q = self.{0}_network(torch.cat([s, a], -1)).squeeze(-1)
    return {1}
)", name, reduce));
}

void TorchScriptWriter::add_dynamics(const std::string& name, models::DynamicsModelImpl& model) {
  add_stacked_mlp(name + "_network", named_child<models::StackedMLPImpl>(model, "network"));
  // The mean head (the first S outputs; a Gaussian head's log-std follows), then as predict_members.
  add_method(fmt::format(R"(def {name}(self, s: Tensor, a: Tensor) -> Tensor:
    x = torch.cat([(s - {s_mean}) / {s_std}, (a - {a_mean}) / {a_std}], -1)
    delta = self.{name}_network(x).narrow(-1, 0, {S})
    return (s + delta * {delta_std} + {delta_mean}).mean(0)
)", fmt::arg("name", name), fmt::arg("S", model.options().state_dim),
      fmt::arg("s_mean", add_tensor(name + "_s_mean", model.s_mean())), fmt::arg("s_std", add_tensor(name + "_s_std", model.s_std())),
      fmt::arg("a_mean", add_tensor(name + "_a_mean", model.a_mean())), fmt::arg("a_std", add_tensor(name + "_a_std", model.a_std())),
      fmt::arg("delta_mean", add_tensor(name + "_delta_mean", model.delta_mean())),
      fmt::arg("delta_std", add_tensor(name + "_delta_std", model.delta_std()))));
}

std::vector<std::string> TorchScriptWriter::add_search_methods(const SearchModules& search) {
  add_dynamics(search_method_names()[0], *search.world_model.ptr());
  add_critic(search_method_names()[1], *search.critic.ptr(), search.reduction);
  return search_method_names();
}

void TorchScriptWriter::add_flow_sampler(const std::string& name, models::FlowPolicyImpl& flow) {
  const auto& o = flow.options();
  add_mlp(name + "_time_mlp", named_child<models::MLPImpl>(flow, "time_mlp"));
  const auto frequencies = add_tensor(name + "_fourier_frequencies", named_parameter(flow, "fourier_frequencies"));
  // The input layer split into its state, action and time columns, as sample_from_noise does.
  const auto input_weight = named_parameter(flow, "input.weight");
  const auto w_state = add_tensor(name + "_input_state_t", input_weight.narrow(1, 0, o.state_dim).t());
  const auto w_action = add_tensor(name + "_input_action_t", input_weight.narrow(1, o.state_dim, o.action_dim).t());
  const auto w_time = add_tensor(name + "_input_time_t", input_weight.narrow(1, o.state_dim + o.action_dim, o.time_embedding_dim).t());
  const auto input_bias = add_tensor(name + "_input_bias", named_parameter(flow, "input.bias"));
  std::string trunk;
  for (int64_t b = 0; b < o.blocks; ++b) {
    std::string branch = "h";
    if (o.layer_norm) {
      trunk += fmt::format("    branch = torch.layer_norm(h, [{}], {}, {})\n", o.width,
                           add_tensor(fmt::format("{}_block_norm{}_weight", name, b), named_parameter(flow, fmt::format("block_norm{}.weight", b))),
                           add_tensor(fmt::format("{}_block_norm{}_bias", name, b), named_parameter(flow, fmt::format("block_norm{}.bias", b))));
      branch = "branch";
    }
    const auto inner = linear(fmt::format("{}_block_in{}", name, b), named_child<torch::nn::LinearImpl>(flow, fmt::format("block_in{}", b)), branch);
    trunk += fmt::format("    branch = {}\n", activation_source(o.activation, inner));
    trunk += fmt::format("    h = h + {}\n", linear(fmt::format("{}_block_out{}", name, b), named_child<torch::nn::LinearImpl>(flow, fmt::format("block_out{}", b)), "branch"));
  }
  trunk += fmt::format("    return {}\n", linear(name + "_output", named_child<torch::nn::LinearImpl>(flow, "output"), activation_source(o.activation, "h")));
  add_method(fmt::format("def {}_trunk(self, h: Tensor) -> Tensor:\n{}", name, trunk));
  add_method(fmt::format(R"(def {name}_time_embedding(self, t: Tensor) -> Tensor:
    phase = 2.0 * {pi} * t.reshape([-1, 1]) * {freq}.unsqueeze(0)
    return self.{name}_time_mlp(torch.cat([torch.cos(phase), torch.sin(phase)], -1))
)", fmt::arg("name", name), fmt::arg("pi", fmt::format("{:.17g}", M_PI)), fmt::arg("freq", frequencies)));
  add_method(fmt::format(R"(def {name}(self, s: Tensor, noise: Tensor) -> Tensor:
    batch = s.size(0)
    n = noise.size(1)
    state_part = (torch.matmul(s, {w_state}) + {bias}).unsqueeze(1).expand([batch, n, {width}]).reshape([batch * n, {width}])
    x = noise.reshape([batch * n, {A}])
    dt = 1.0 / {steps}
    for step in range({steps}):
        t = torch.full([1], step * dt, dtype=s.dtype, device=s.device)
        time_part = torch.matmul(self.{name}_time_embedding(t), {w_time})
        h = state_part + time_part + torch.matmul(x, {w_action})
        x = x + dt * self.{name}_trunk(h){step_clip}
    return torch.clamp(x, -{clip}, {clip}).reshape([batch, n, {A}])
)", fmt::arg("name", name), fmt::arg("w_state", w_state), fmt::arg("bias", input_bias), fmt::arg("width", o.width),
      fmt::arg("A", o.action_dim), fmt::arg("steps", o.sampling_steps), fmt::arg("w_time", w_time),
      fmt::arg("w_action", w_action), fmt::arg("clip", fmt::format("{:.17g}", o.action_clip)),
      fmt::arg("step_clip", o.clip_each_step ? fmt::format("\n        x = torch.clamp(x, -{0:.17g}, {0:.17g})", o.action_clip) : std::string())));
}

void export_flow_policy(const std::string& class_name, models::FlowPolicyImpl& flow, const std::string& path,
                        const ExportMetadata& metadata) {
  TorchScriptWriter writer(class_name);
  writer.add_flow_sampler("flow", flow);
  writer.add_method(fmt::format(R"(def act_from_noise(self, obs: Tensor, noise: Tensor) -> Tensor:
    return self.flow(obs, noise.unsqueeze(1)).squeeze(1)

def forward(self, obs: Tensor) -> Tensor:
    noise = torch.randn([obs.size(0), {}], dtype=obs.dtype, device=obs.device)
    return self.act_from_noise(obs, noise)
)", flow.options().action_dim));
  writer.save(path, metadata);
}

void TorchScriptWriter::add_pixel_encoder(const std::string& name, models::MultiCameraEncoderImpl& encoder) {
  const auto& o = encoder.options();
  std::string arguments, parts;
  for (size_t k = 0; k < o.cameras.size(); ++k) {
    auto& camera = encoder.camera(k);
    const std::string method = fmt::format("{}_camera{}", name, k);
    std::string body = "    h = images.permute([0, 3, 1, 2]).float() / 255.0 - 0.5\n";
    for (size_t i = 0; i < camera->convs().size(); ++i) {
      const auto& conv = camera->convs()[i];
      body += fmt::format("    h = torch.relu(torch.conv2d(h, {}, {}, [{}, {}]))\n",
                          add_tensor(fmt::format("{}_conv{}_weight", method, i), conv->weight),
                          add_tensor(fmt::format("{}_conv{}_bias", method, i), conv->bias), i == 0 ? 2 : 1, i == 0 ? 2 : 1);
    }
    const int64_t features = o.encoder.feature_dim;
    body += fmt::format("    h = {}\n", linear(method + "_linear", named_child<torch::nn::LinearImpl>(*camera, "linear"), "torch.flatten(h, 1)"));
    const auto& norm = named_child<torch::nn::LayerNormImpl>(*camera, "norm");
    body += fmt::format("    return torch.tanh(torch.layer_norm(h, [{}], {}, {}, {:.17g}))\n", features,
                        add_tensor(method + "_norm_weight", norm.weight), add_tensor(method + "_norm_bias", norm.bias),
                        norm.options.eps());
    add_method(fmt::format("def {}(self, images: Tensor) -> Tensor:\n{}", method, body));
    arguments += fmt::format("{}: Tensor, ", o.cameras[k]);
    parts += fmt::format("self.{}({}), ", method, o.cameras[k]);
  }
  std::string body = fmt::format("    parts = [{}]\n", parts.substr(0, parts.size() - 2));
  if (o.proprio_dim > 0) body += "    parts.append(proprio.float())\n";
  if (o.vocab_size > 0) {
    body += fmt::format(R"(    ids = tokens.long()
    embedded = torch.embedding({}, ids)
    mask = (ids != 0).to(embedded.dtype).unsqueeze(-1)
    parts.append((embedded * mask).sum(1) / torch.clamp(mask.sum(1), min=1.0))
)", add_tensor(name + "_instruction_weight", encoder.instruction_embedding()->weight));
  }
  add_method(fmt::format("def {}(self, {}proprio: Tensor, tokens: Tensor) -> Tensor:\n{}    return torch.cat(parts, 1)\n",
                         name, arguments, body));
}

void TorchScriptWriter::add_submodule(const std::string& name, const torch::jit::Module& module) {
  module_.register_module(name, module);
}

void TorchScriptWriter::add_method(const std::string& source) { source_ += source + "\n"; }

void TorchScriptWriter::save(const std::string& path, const ExportMetadata& metadata) {
  module_.register_attribute("kind", c10::StringType::get(), metadata.kind);
  module_.register_attribute("task", c10::StringType::get(), metadata.task);
  c10::List<std::string> keys;
  for (const auto& key : metadata.obs_keys) keys.push_back(key);
  module_.register_attribute("obs_keys", c10::ListType::ofStrings(), keys);
  module_.register_attribute("state_dim", c10::IntType::get(), metadata.state_dim);
  module_.register_attribute("action_dim", c10::IntType::get(), metadata.action_dim);
  c10::List<std::string> search_methods;
  if (metadata.search)
    for (const auto& method : add_search_methods(*metadata.search)) search_methods.push_back(method);
  module_.register_attribute("search_methods", c10::ListType::ofStrings(), search_methods);
  try {
    module_.define(source_);
  } catch (const c10::Error& error) {
    throw std::logic_error(fmt::format("export: the generated TorchScript does not compile: {}", error.what_without_backtrace()));
  }
  module_.eval();
  if (std::filesystem::is_directory(path)) throw std::runtime_error(fmt::format("--out '{}' is a folder: name the .pt file to write", path));
  std::ostringstream bytes;
  module_.save(bytes);
  write_file_atomically(path, bytes.str());
}

namespace {

// The world model and critic that the run's search uses (make_qwm_policy), or none without
// world_model.path. Throws one line for a missing or mismatched world model and for a critic
// that the export cannot reduce as the search does.
std::optional<SearchModules> search_modules(LoadedRun& run) {
  if (run.config.world_model.path.empty()) return std::nullopt;
  SearchModules modules;
  modules.world_model = load_frozen_world_model(run.config.world_model.path, run.state_dim, run.action_dim, torch::kCPU);
  const auto* critic = dynamic_cast<const search::EnsembleCritic*>(&run.agent->search_critic());
  if (critic == nullptr)
    throw std::runtime_error(fmt::format("qwm export: agent {} searches with a critic that is not a Q ensemble; only "
                                         "its policy exports (a run without world_model.path)", run.agent->kind()));
  using Kind = search::CriticReduction::Kind;
  const auto& reduction = critic->reduction();
  if (reduction.kind != Kind::Mean && reduction.kind != Kind::Min)
    throw std::runtime_error(fmt::format("qwm export: search.critic = {} is not exported (mean and min are, of either ensemble)",
                                         search::to_string(reduction)));
  modules.critic = critic->ensemble();
  modules.reduction = reduction.kind == Kind::Mean ? ExportedReduction::Mean : ExportedReduction::Min;
  return modules;
}

}  // namespace

std::vector<std::string> export_run(const std::string& run_dir, const std::string& out, const std::string& checkpoint) {
  check_checkpoint_name(checkpoint);
  if (envs::is_pixel_task(load_run_config_for_resume(run_dir, {}).task)) {
    export_pixel_run(run_dir, out, checkpoint);
    return {};
  }
  auto run = load_run_agent(run_dir, {}, checkpoint);
  ExportMetadata metadata{run.agent->kind(), run.config.task, run.config.replay.obs_keys, run.state_dim, run.action_dim};
  metadata.search = search_modules(run);
  run.agent->export_policy(out, metadata);
  return metadata.search ? search_method_names() : std::vector<std::string>{};
}

}  // namespace qwm
