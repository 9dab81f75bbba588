#include "qwm/agent.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>

#include "qwm/agent_base.h"
#include "qwm/agent_registry.h"
#include "qwm/device.h"
#include "qwm/seed_schedule.h"

namespace qwm {

std::unique_ptr<Agent> make_agent(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return agent_entry(config.agent).make(config, state_dim, action_dim);
}

void copy_networks(Agent& from, Agent& to) {
  const auto source = from.network_tensors();
  auto target = to.network_tensors();
  if (from.kind() != to.kind() || source.size() != target.size())
    throw std::invalid_argument(fmt::format("copy_networks: a {} agent ({} tensors) cannot be copied into a {} agent ({})",
                                            from.kind(), source.size(), to.kind(), target.size()));
  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < source.size(); ++i) {
    if (!source[i].sizes().equals(target[i].sizes()))
      throw std::invalid_argument(fmt::format("copy_networks: tensor {} has shape [{}] in the source, [{}] in the target", i,
                                              fmt::join(source[i].sizes(), ", "), fmt::join(target[i].sizes(), ", ")));
    target[i].copy_(source[i]);
  }
}

namespace detail {

AgentBase::AgentBase(const RunConfig& config, int64_t state_dim, int64_t action_dim, bool with_q_critic)
    : train_(config.train),
      state_dim_(state_dim),
      action_dim_(action_dim),
      device_(qwm::parse_device(config.device)),
      generator_(at::make_generator<at::CPUGeneratorImpl>(seed_of(static_cast<uint64_t>(config.seed), SeedStream::agent()))),
      target_entropy_(-config.train.target_entropy_scale * static_cast<double>(action_dim)) {
  // Module initialisation draws from torch's global generator: seed it for reproducible weights.
  torch::manual_seed(static_cast<uint64_t>(config.seed));
  log_temperature_ = torch::full({1}, std::log(config.train.init_temperature),
                                 torch::TensorOptions().device(device_))
                         .set_requires_grad(true);
  temperature_optimizer_ = std::make_unique<torch::optim::Adam>(
      std::vector<torch::Tensor>{log_temperature_}, torch::optim::AdamOptions(config.train.lr));
  if (!with_q_critic) return;
  auto critic_options = config.critic;
  critic_options.state_dim = state_dim;
  critic_options.action_dim = action_dim;
  critic_options.validate();
  critic_ = models::CriticEnsemble(critic_options);
  critic_->to(device_);
  target_critic_ = critic_->clone_target();
  target_critic_->to(device_);
  search_critic_ = make_critic(config.search.critic);
  critic_trainer_ = std::make_unique<models::CriticTrainer>(critic_, target_critic_,
                                                            torch::optim::AdamOptions(config.train.lr),
                                                            config.compute.dtype);  // compute.dtype: docs/performance.md
}

models::FlowPolicy AgentBase::make_flow(models::FlowPolicyOptions options) const {
  options.state_dim = state_dim_;
  options.action_dim = action_dim_;
  options.validate();
  models::FlowPolicy flow(options);
  flow->to(device_);
  return flow;
}

std::unique_ptr<search::EnsembleCritic> AgentBase::make_critic(const search::CriticReduction& reduction) {
  return std::make_unique<search::EnsembleCritic>(critic_, reduction, &generator_, target_critic_);
}

models::ValueNet AgentBase::make_value_net(models::ValueNetOptions options) const {
  options.state_dim = state_dim_;
  options.validate();
  models::ValueNet value(options);
  value->to(device_);
  return value;
}

std::vector<torch::Tensor> AgentBase::network_tensors() {
  std::vector<torch::Tensor> tensors{log_temperature_};
  auto add = [&](const torch::nn::Module& module) {
    for (const auto& p : module.parameters(true)) tensors.push_back(p);
    for (const auto& b : module.buffers(true)) tensors.push_back(b);
  };
  if (critic_) {
    add(*critic_);
    add(*target_critic_);
  }
  for (const auto& [key, module] : own_parts().networks) add(*module);
  return tensors;
}

search::Critic::Estimate AgentBase::q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) {
  c10::InferenceMode guard;
  const auto q = critic_->forward(obs.to(device_, torch::kFloat32), actions.to(device_, torch::kFloat32));  // [E, B]
  return {q.mean(0), q.std(0)};
}

std::pair<torch::Tensor, torch::Tensor> AgentBase::critic_step(const Batch& minibatch,
                                                               const torch::Tensor& target) {
  const auto step = critic_trainer_->step(minibatch.obs, minibatch.actions, target, train_.tau);
  return {step.loss, step.q_mean};
}

torch::Tensor AgentBase::temperature_step(const torch::Tensor& log_prob) {
  const auto entropy = -log_prob.detach().mean();
  // jaxrl / RLPD: loss = alpha * (entropy - target): alpha grows when entropy falls below target.
  const auto loss = log_temperature_.exp().squeeze() * (entropy - target_entropy_);
  temperature_optimizer_->zero_grad();
  loss.backward();
  temperature_optimizer_->step();
  return entropy;
}

Metrics AgentBase::update_on_windows(const Batch& batch, int64_t utd, int64_t length,
                                     const std::function<Metrics(const Batch&)>& step) const {
  if (utd < 1 || batch.size() % (utd * length) != 0)
    throw std::invalid_argument(fmt::format("{} update: {} rows are not {} batches of windows of {} steps", kind(),
                                            batch.size(), utd, length));
  const Batch all = on_device(batch);
  const int64_t rows = all.size() / utd;
  Metrics sum;
  for (int64_t i = 0; i < utd; ++i) {
    const auto metrics = step(all.slice(i * rows, rows));
    if (sum.empty()) sum = metrics;
    else
      for (size_t k = 0; k < sum.size(); ++k) sum[k].second += metrics[k].second;
  }
  for (auto& m : sum) m.second /= static_cast<double>(utd);
  return sum;
}

Metrics AgentBase::update(const Batch& batch, int64_t utd) {
  if (utd < 1 || batch.size() % utd != 0)
    throw std::invalid_argument(fmt::format("update: {} rows cannot be split into {} minibatches", batch.size(), utd));
  const Batch all = on_device(batch);
  const int64_t rows = all.size() / utd;
  torch::Tensor loss_sum, q_sum;
  Metrics critic_metrics;
  for (int64_t i = 0; i < utd; ++i) {
    auto [loss, q] = value_step(all.slice(i * rows, rows));
    loss_sum = i == 0 ? loss : loss_sum + loss;
    q_sum = i == 0 ? q : q_sum + q;
  }
  Metrics metrics{{"critic_loss", loss_sum.item<double>() / utd}, {"q_mean", q_sum.item<double>() / utd}};
  for (auto& m : update_policy(all.slice((utd - 1) * rows, rows))) metrics.push_back(m);
  return metrics;
}

void AgentBase::save(torch::serialize::OutputArchive& archive) const {
  archive.write("agent/kind", torch::tensor(agent_entry(kind()).checkpoint_code));
  archive.write("agent/dims", torch::tensor({state_dim_, action_dim_}, torch::kLong));
  if (critic_) {
    write_module(archive, "agent/critic", *critic_);
    write_module(archive, "agent/target_critic", *target_critic_);
    write_optimizer(archive, "agent/critic_optimizer", critic_trainer_->optimizer());
  }
  archive.write("agent/log_temperature", log_temperature_.detach().cpu());
  write_optimizer(archive, "agent/temperature_optimizer", *temperature_optimizer_);
  archive.write("agent/generator", generator_.get_state());
  const auto parts = own_parts();
  for (const auto& [key, module] : parts.networks) write_module(archive, key, *module);
  for (const auto& [key, optimizer] : parts.optimizers) write_optimizer(archive, key, *optimizer);
}

void AgentBase::load(torch::serialize::InputArchive& archive) {
  torch::Tensor kind_tensor, dims;
  archive.read("agent/kind", kind_tensor);
  archive.read("agent/dims", dims);
  const std::string& saved_kind = agent_of_checkpoint_code(kind_tensor.item<int64_t>()).kind;
  if (saved_kind != kind())
    throw std::runtime_error(fmt::format("checkpoint holds a {} agent but the config says agent = {}", saved_kind, kind()));
  if (dims[0].item<int64_t>() != state_dim_ || dims[1].item<int64_t>() != action_dim_)
    throw std::runtime_error(fmt::format("checkpoint agent has state/action dims {}/{} but this task has {}/{}",
                                         dims[0].item<int64_t>(), dims[1].item<int64_t>(), state_dim_, action_dim_));
  if (critic_) {
    read_module(archive, "agent/critic", *critic_);
    read_module(archive, "agent/target_critic", *target_critic_);
    read_optimizer(archive, "agent/critic_optimizer", critic_trainer_->optimizer());
  }
  torch::Tensor log_temperature;
  archive.read("agent/log_temperature", log_temperature);
  {
    torch::NoGradGuard no_grad;
    log_temperature_.copy_(log_temperature);
  }
  read_optimizer(archive, "agent/temperature_optimizer", *temperature_optimizer_);
  torch::Tensor state;
  archive.read("agent/generator", state);
  generator_.set_state(state);
  const auto parts = own_parts();
  for (const auto& [key, module] : parts.networks) read_module(archive, key, *module);
  for (const auto& [key, optimizer] : parts.optimizers) read_optimizer(archive, key, *optimizer);
}

namespace {
// Every parameter and buffer shape, flattened with -1 separators: torch's loader would silently
// resize a mismatched tensor, so shapes are compared before loading.
torch::Tensor shape_signature(const torch::nn::Module& module) {
  std::vector<int64_t> values;
  for (const auto& p : module.named_parameters(true)) {
    for (auto d : p.value().sizes()) values.push_back(d);
    values.push_back(-1);
  }
  for (const auto& b : module.named_buffers(true)) {
    for (auto d : b.value().sizes()) values.push_back(d);
    values.push_back(-1);
  }
  return torch::tensor(values, torch::kLong);
}
}  // namespace

void write_module(torch::serialize::OutputArchive& archive, const std::string& key, const torch::nn::Module& module) {
  archive.write(key + "/shapes", shape_signature(module));
  torch::serialize::OutputArchive sub;
  module.save(sub);
  archive.write(key, sub);
}

void read_module(torch::serialize::InputArchive& archive, const std::string& key, torch::nn::Module& module) {
  torch::Tensor shapes;
  archive.read(key + "/shapes", shapes);
  if (!torch::equal(shapes, shape_signature(module)))
    throw std::runtime_error(fmt::format(
        "checkpoint entry '{}' was saved with other network sizes than this config's: resume with "
        "the run's own config.yaml (same critic/actor/flow/edit sections)", key));
  torch::serialize::InputArchive sub;
  archive.read(key, sub);
  try {
    module.load(sub);
  } catch (const c10::Error& e) {
    throw std::runtime_error(fmt::format("checkpoint entry '{}' does not fit this config's network ({})", key,
                                         e.what_without_backtrace()));
  }
}

}  // namespace detail
}  // namespace qwm
