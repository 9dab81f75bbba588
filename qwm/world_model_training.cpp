#include "qwm/world_model_training.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <numeric>
#include <optional>
#include <random>

#include "qwm/device.h"
#include "qwm/distributed.h"
#include "qwm/gradient_buckets.h"
#include "qwm/run/training_checkpoint.h"
#include "qwm/runtime.h"

namespace qwm {
namespace {

constexpr int64_t kCheckpointMagic = 0x51574D574D4331;  // "QWMWMC1"

// Rows of the listed demos.
torch::Tensor episode_rows(const DemoData& demos, const std::vector<int64_t>& episodes) {
  std::vector<int64_t> rows;
  for (auto e : episodes)
    for (int64_t t = 0; t < demos.episode_lengths[e]; ++t) rows.push_back(demos.episode_starts[e] + t);
  return torch::tensor(rows, torch::kLong);
}

// Start rows t of every window [t, t + h) that stays inside one demo.
torch::Tensor window_starts(const DemoData& demos, const std::vector<int64_t>& episodes, int64_t h) {
  std::vector<int64_t> rows;
  for (auto e : episodes)
    for (int64_t t = 0; t + h <= demos.episode_lengths[e]; ++t) rows.push_back(demos.episode_starts[e] + t);
  return torch::tensor(rows, torch::kLong);
}

}  // namespace

std::vector<HorizonError> open_loop_errors(models::DynamicsModel& model, const DemoData& demos,
                                           const std::vector<int64_t>& episodes,
                                           const std::vector<int64_t>& horizons) {
  c10::InferenceMode guard;
  const auto& all = demos.transitions;
  const auto device = model->s_mean().device();
  const auto scale = model->s_std().to(torch::kCPU).clamp_min(1e-6);
  std::vector<HorizonError> out;
  for (auto h : horizons) {
    HorizonError e;
    e.horizon = h;
    const auto starts = window_starts(demos, episodes, h);
    e.train_windows = starts.numel();
    if (starts.numel() == 0) {
      out.push_back(e);
      continue;
    }
    auto s = all.obs.index_select(0, starts).to(device);
    for (int64_t j = 0; j < h; ++j) s = model->predict(s, all.actions.index_select(0, starts + j).to(device));
    const auto truth = all.next_obs.index_select(0, starts + (h - 1));
    const auto start_obs = all.obs.index_select(0, starts);
    e.train_mse = ((s.to(torch::kCPU) - truth) / scale).pow(2).mean().item<double>();
    e.train_copy_mse = ((start_obs - truth) / scale).pow(2).mean().item<double>();
    out.push_back(e);
  }
  return out;
}

namespace {

// Whole demos held out: validation_fraction of them (at least one when there are two, never all),
// by a permutation seeded with `seed`; both lists sorted.
struct DemoSplit {
  std::vector<int64_t> training, validation;
};
DemoSplit split_demos(int64_t n_demos, double validation_fraction, uint64_t seed) {
  if (n_demos == 0) throw std::runtime_error("train-wm: the data holds no demos");
  std::vector<int64_t> order(n_demos);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  int64_t n_validation = static_cast<int64_t>(std::llround(validation_fraction * n_demos));
  if (validation_fraction > 0 && n_demos >= 2) n_validation = std::max<int64_t>(n_validation, 1);
  n_validation = std::min(n_validation, n_demos - 1);
  DemoSplit split{{order.begin() + n_validation, order.end()}, {order.begin(), order.begin() + n_validation}};
  std::sort(split.validation.begin(), split.validation.end());
  std::sort(split.training.begin(), split.training.end());
  return split;
}

// One train_world_model call: the data on the device, the model, Adam and the sampling generator,
// the checkpoint (qwm/run/training_checkpoint.h) and the loop.
class WorldModelTrainer {
 public:
  WorldModelTrainer(const DemoData& demos, const WorldModelTrainingOptions& options, WorldModelReport& report,
                    const WorldModelProgress& progress, const WorldModelCheckpoint& checkpoint, ProcessGroup* group);
  models::DynamicsModel run();

 private:
  models::DynamicsModel make_model();
  std::vector<HorizonError> errors_now();
  void save();
  void resume();
  torch::Tensor gradient_step();
  void report_loss();  // every eval_every steps and at the end

  const DemoData& demos_;
  const WorldModelTrainingOptions& options_;
  WorldModelReport& report_;
  const WorldModelProgress& progress_;
  const WorldModelCheckpoint& checkpoint_;
  ProcessGroup* const group_;
  const int world_size_;
  const bool rank_zero_;
  const DemoSplit split_;
  const torch::Device device_;
  const torch::Tensor train_rows_, s_, a_, s_next_;  // the training split's transitions on the device
  models::DynamicsModel model_;
  torch::optim::Adam optimizer_;
  at::Generator generator_;
  int64_t step_ = 0;
  torch::Tensor loss_sum_;  // since the last report
  int64_t loss_count_ = 0;
  std::optional<GradientBuckets> buckets_;
};

WorldModelTrainer::WorldModelTrainer(const DemoData& demos, const WorldModelTrainingOptions& options,
                                     WorldModelReport& report, const WorldModelProgress& progress,
                                     const WorldModelCheckpoint& checkpoint, ProcessGroup* group)
    : demos_(demos),
      options_(options),
      report_(report),
      progress_(progress),
      checkpoint_(checkpoint),
      group_(group),
      world_size_(group != nullptr ? group->world_size() : 1),
      rank_zero_(group == nullptr || group->rank() == 0),
      split_(split_demos(static_cast<int64_t>(demos.episode_starts.size()), options.validation_fraction, options.seed)),
      device_(parse_device(options.device)),
      train_rows_(episode_rows(demos, split_.training)),
      s_(demos.transitions.obs.index_select(0, train_rows_).to(device_)),
      a_(demos.transitions.actions.index_select(0, train_rows_).to(device_)),
      s_next_(demos.transitions.next_obs.index_select(0, train_rows_).to(device_)),
      model_(make_model()),
      optimizer_(model_->parameters(), torch::optim::AdamOptions(options.lr)),
      generator_(at::make_generator<at::CPUGeneratorImpl>(options.seed + 1)),
      loss_sum_(torch::zeros({}, torch::TensorOptions().device(device_))) {}

models::DynamicsModel WorldModelTrainer::make_model() {
  report_.world_size = world_size_;
  report_.train_demos = static_cast<int64_t>(split_.training.size());
  report_.validation_demos = static_cast<int64_t>(split_.validation.size());
  report_.train_transitions = train_rows_.numel();
  report_.validation_transitions = demos_.transitions.obs.size(0) - train_rows_.numel();
  torch::manual_seed(options_.seed);
  auto model_options = options_.model;
  model_options.state_dim = demos_.state_dim();
  model_options.action_dim = demos_.action_dim();
  model_options.validate();
  auto model = naming_out_of_memory("world_model.model.hidden_sizes or world_model.model.ensemble_size",
                                    [&] { return models::DynamicsModel(model_options); });
  model->to(device_);
  model->set_normalization_from_transitions(s_, a_, s_next_);
  if (group_ != nullptr) group_->broadcast(model->parameters());  // rank 0's initial weights everywhere
  return model;
}

std::vector<HorizonError> WorldModelTrainer::errors_now() {
  model_->eval();
  auto train_errors = open_loop_errors(model_, demos_, split_.training, options_.horizons);
  const auto validation_errors = open_loop_errors(model_, demos_, split_.validation, options_.horizons);
  for (size_t i = 0; i < train_errors.size(); ++i) {
    train_errors[i].validation_mse = validation_errors[i].train_mse;
    train_errors[i].validation_copy_mse = validation_errors[i].train_copy_mse;
    train_errors[i].validation_windows = validation_errors[i].train_windows;
  }
  model_->train();
  return train_errors;
}

void WorldModelTrainer::save() {
  if (checkpoint_.path.empty()) return;
  if (group_ != nullptr) {  // the loss sum since the last report, as every rank will resume it: the ranks' mean
    auto sums = loss_sum_.to(torch::kFloat32).reshape({1});
    group_->all_reduce_mean({sums});
    loss_sum_.fill_(sums.item<double>());
  }
  if (!rank_zero_) return;
  save_training_checkpoint(checkpoint_.path, [&](torch::serialize::OutputArchive& archive) {
    torch::serialize::OutputArchive model_archive, optimizer_archive;
    archive.write("magic", torch::tensor(kCheckpointMagic));
    archive.write("counters", torch::tensor({step_, loss_count_, report_.train_transitions}, torch::kLong));
    archive.write("losses", torch::tensor({loss_sum_.item<double>(), report_.final_loss}, torch::kFloat64));
    archive.write("generator", generator_.get_state());
    model_->save(model_archive);
    optimizer_.save(optimizer_archive);
    archive.write("model", model_archive);
    archive.write("optimizer", optimizer_archive);
  });
}

void WorldModelTrainer::resume() {
  const auto& path = checkpoint_.path;
  torch::serialize::InputArchive model_archive, optimizer_archive;
  torch::Tensor magic, counters, losses, state;
  read_training_checkpoint(path, "train-wm", [&](torch::serialize::InputArchive& archive) {
    archive.read("magic", magic);
    archive.read("counters", counters);
    archive.read("losses", losses);
    archive.read("generator", state);
    archive.read("model", model_archive);
    archive.read("optimizer", optimizer_archive);
  });
  if (!has_magic(magic, kCheckpointMagic) || counters.numel() != 3 || losses.numel() != 2)
    throw std::runtime_error(fmt::format("'{}' is not a train-wm checkpoint", path));
  if (counters[2].item<int64_t>() != report_.train_transitions)
    throw std::runtime_error(fmt::format("train-wm checkpoint '{}' was trained on {} transitions, this data and seed "
                                         "give {}: resume with the same --data and seed",
                                         path, counters[2].item<int64_t>(), report_.train_transitions));
  load_training_state(path, "train-wm", [&] {
    model_->load(model_archive);
    optimizer_.load(optimizer_archive);
    generator_.set_state(state);
  });
  step_ = counters[0].item<int64_t>();
  loss_count_ = counters[1].item<int64_t>();
  loss_sum_.fill_(losses[0].item<double>());
  report_.final_loss = losses[1].item<double>();
}

torch::Tensor WorldModelTrainer::gradient_step() {
  return naming_out_of_memory("world_model.batch or the model sizes", [&] {
    // One global batch, the same on every rank; this rank learns from its slice of it.
    auto index = torch::randint(train_rows_.numel(), {options_.batch * world_size_}, generator_,
                                torch::TensorOptions().dtype(torch::kLong));
    if (group_ != nullptr) index = index.narrow(0, group_->rank() * options_.batch, options_.batch);
    index = index.to(device_);
    auto batch_loss = model_->loss(s_.index_select(0, index), a_.index_select(0, index), s_next_.index_select(0, index));
    optimizer_.zero_grad();
    batch_loss.backward();
    if (buckets_) report_.all_reduce_seconds += buckets_->finish();  // the all-reduces started during backward
    optimizer_.step();
    return batch_loss;
  });
}

void WorldModelTrainer::report_loss() {
  auto mean_loss = loss_sum_.to(torch::kFloat32).reshape({1}) / loss_count_;
  if (group_ != nullptr) group_->all_reduce_mean({mean_loss});  // the loss of the global batches
  report_.final_loss = mean_loss.item<double>();
  if (!std::isfinite(report_.final_loss))
    throw std::runtime_error(fmt::format("train-wm: the loss became {} at step {}: lower lr", report_.final_loss, step_));
  loss_sum_.zero_();
  loss_count_ = 0;
  if (rank_zero_) {
    report_.errors = errors_now();
    if (progress_) progress_(step_, report_.final_loss, report_.errors);
  }
}

models::DynamicsModel WorldModelTrainer::run() {
  if (checkpoint_.resume) resume();
  if (group_ != nullptr) buckets_.emplace(*group_, model_->parameters(), options_.bucket_kb * 1024);
  report_.buckets = buckets_ ? buckets_->buckets() : 0;
  const auto started = std::chrono::steady_clock::now();
  while (step_ < options_.steps) {
    ++step_;
    loss_sum_ += gradient_step().detach();
    ++loss_count_;
    if (step_ % options_.eval_every == 0 || step_ == options_.steps) report_loss();
    if (options_.checkpoint_every > 0 && step_ % options_.checkpoint_every == 0 && step_ < options_.steps) save();
  }
  report_.step_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  save();
  if (report_.errors.empty() && rank_zero_) report_.errors = errors_now();  // resumed at its last step
  model_->eval();
  model_->to(torch::kCPU);  // world_model.pt loads on any machine; the search moves it to its device
  return model_;
}

}  // namespace

models::DynamicsModel train_world_model(const DemoData& demos, const WorldModelTrainingOptions& options,
                                        WorldModelReport& report, const WorldModelProgress& progress,
                                        const WorldModelCheckpoint& checkpoint, ProcessGroup* group) {
  return WorldModelTrainer(demos, options, report, progress, checkpoint, group).run();
}

}  // namespace qwm
