#include "qwm/pixel_agent.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/script.h>
#include <torch/torch.h>

#include <filesystem>

#include "envs/tasks/libero_language.h"
#include "models/zip_check.h"
#include "qwm/agent_base.h"
#include "qwm/agent_registry.h"

namespace qwm {

models::MultiCameraEncoderOptions pixel_encoder_options(const RunConfig& config, int64_t proprio_dim) {
  const auto& p = config.pixel;
  models::MultiCameraEncoderOptions options;
  options.cameras = p.cameras;
  options.encoder.image_size = p.image_size;
  options.encoder.frame_stack = p.frame_stack;
  options.encoder.conv_channels = p.conv_channels;
  options.encoder.conv_layers = p.conv_layers;
  options.encoder.feature_dim = p.feature_dim;
  options.encoder.shift_pad = p.shift_pad;
  options.encoder.augment = p.shift_pad > 0;
  options.proprio_dim = proprio_dim;
  options.vocab_size = p.instruction ? static_cast<int64_t>(envs::tasks::instruction_vocabulary().size()) + 1 : 0;
  options.instruction_dim = p.instruction_dim;
  options.validate();
  return options;
}

PixelAgent::PixelAgent(const RunConfig& config, int64_t proprio_dim, int64_t action_dim) {
  // The encoder is trained by the critic's loss and wired into the updates of the registry's pixel agents only.
  if (!agent_entry(config.agent).pixels)
    throw std::invalid_argument(fmt::format("agent = {} learns from states only: the pixel tasks take {}", config.agent,
                                            fmt::join(agent_kinds_where([](const AgentEntry& e) { return e.pixels; }), " or ")));
  const auto options = pixel_encoder_options(config, proprio_dim);
  feature_dim_ = options.feature_dim();
  inner_ = make_agent(config, feature_dim_, action_dim);  // seeds torch's generator for its weights
  encoder_ = models::MultiCameraEncoder(options);
  encoder_->set_compute(config.compute.conv());  // compute.dtype, compute.channels_last: docs/performance.md
  encoder_->to(inner_->device());
  encoder_optimizer_ = std::make_unique<torch::optim::Adam>(encoder_->parameters(),
                                                            torch::optim::AdamOptions(config.train.lr));
}

PixelAgent::~PixelAgent() = default;

torch::Tensor PixelAgent::act(const models::PixelObservation& obs, ActMode mode) {
  torch::Tensor features;
  {
    c10::InferenceMode guard;
    encoder_->eval();
    features = encoder_->forward(obs.to(device()), /*detach=*/true);
    encoder_->train();
  }
  return inner_->act(features, mode);
}

Batch PixelAgent::encode(const PixelBatch& minibatch, bool with_gradient) {
  const PixelBatch b = minibatch.to(device());
  Batch out;
  encoder_->train();
  out.obs = encoder_->forward(b.obs, /*detach=*/!with_gradient, generator());
  out.next_obs = encoder_->forward(b.next_obs, /*detach=*/true, generator());
  out.actions = b.actions;
  out.rewards = b.rewards;
  out.terminals = b.terminals;
  return out;
}

Metrics PixelAgent::update_critic(const PixelBatch& minibatch) {
  const Batch features = encode(minibatch, /*with_gradient=*/true);
  encoder_optimizer_->zero_grad();
  auto metrics = inner_->update_critic(features);  // its backward reaches the encoder
  encoder_optimizer_->step();
  return metrics;
}

Metrics PixelAgent::update_policy(const PixelBatch& minibatch) {
  return inner_->update_policy(encode(minibatch, /*with_gradient=*/false));
}

Metrics PixelAgent::update(const PixelBatch& batch, int64_t utd) {
  if (utd < 1 || batch.size() % utd != 0)
    throw std::invalid_argument(fmt::format("update: {} rows cannot be split into {} minibatches", batch.size(), utd));
  const int64_t rows = batch.size() / utd;
  double loss = 0, q = 0;
  for (int64_t i = 0; i < utd; ++i) {
    const auto m = update_critic(batch.slice(i * rows, rows));
    loss += m.at(0).second;
    q += m.at(1).second;
  }
  Metrics metrics{{"critic_loss", loss / utd}, {"q_mean", q / utd}};
  for (auto& m : update_policy(batch.slice((utd - 1) * rows, rows))) metrics.push_back(m);
  return metrics;
}

void PixelAgent::export_policy(const std::string& path, const ExportMetadata& metadata) {
  const std::string inner_path = path + ".inner.tmp";
  inner_->export_policy(inner_path, metadata);
  torch::jit::Module inner = models::load_checked_torchscript(inner_path);
  std::filesystem::remove(inner_path);
  TorchScriptWriter writer(inner_->kind() == "expo" ? "PixelExpoPolicy" : "PixelRlpdPolicy");
  writer.add_pixel_encoder("encoder", *encoder_);
  writer.add_submodule("policy", inner);
  std::string arguments, names;
  for (const auto& camera : encoder_->options().cameras) {
    arguments += camera + ": Tensor, ";
    names += camera + ", ";
  }
  writer.add_method(fmt::format(R"(def forward(self, {args}proprio: Tensor, tokens: Tensor) -> Tensor:
    return self.policy.forward(self.encoder({names}proprio, tokens))
)", fmt::arg("args", arguments), fmt::arg("names", names)));
  if (inner.find_method("act_from_noise"))
    writer.add_method(fmt::format(R"(def act_from_noise(self, {args}proprio: Tensor, tokens: Tensor, noise: Tensor) -> Tensor:
    return self.policy.act_from_noise(self.encoder({names}proprio, tokens), noise)
)", fmt::arg("args", arguments), fmt::arg("names", names)));
  writer.save(path, metadata);
}

void PixelAgent::save(torch::serialize::OutputArchive& archive) const {
  inner_->save(archive);
  archive.write("pixel/feature_dim", torch::tensor(feature_dim_));
  detail::write_module(archive, "pixel/encoder", *encoder_);
  detail::write_optimizer(archive, "pixel/encoder_optimizer", *encoder_optimizer_);
}

void PixelAgent::load(torch::serialize::InputArchive& archive) {
  torch::Tensor dim;
  try {
    archive.read("pixel/feature_dim", dim);
  } catch (const c10::Error&) {
    throw std::runtime_error("the checkpoint holds no pixel encoder: it was written by a state-task run");
  }
  if (dim.item<int64_t>() != feature_dim_)
    throw std::runtime_error(fmt::format("checkpoint encoder has {} features but this config gives {}: check the pixel section",
                                         dim.item<int64_t>(), feature_dim_));
  inner_->load(archive);
  detail::read_module(archive, "pixel/encoder", *encoder_);
  detail::read_optimizer(archive, "pixel/encoder_optimizer", *encoder_optimizer_);
}

}  // namespace qwm
