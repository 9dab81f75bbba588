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

#include "models/atomic_file.h"
#include "models/zip_check.h"
#include "qwm/device.h"
#include "qwm/distributed.h"
#include "qwm/gradient_buckets.h"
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

models::DynamicsModel train_world_model(const DemoData& demos, const WorldModelTrainingOptions& options,
                                        WorldModelReport& report, const WorldModelProgress& progress,
                                        const WorldModelCheckpoint& checkpoint, ProcessGroup* group) {
  const int world_size = group != nullptr ? group->world_size() : 1;
  const bool rank_zero = group == nullptr || group->rank() == 0;
  report.world_size = world_size;
  const int64_t n_demos = static_cast<int64_t>(demos.episode_starts.size());
  if (n_demos == 0) throw std::runtime_error("train-wm: the data holds no demos");
  std::vector<int64_t> order(n_demos);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(options.seed);
  std::shuffle(order.begin(), order.end(), rng);
  int64_t n_validation = static_cast<int64_t>(std::llround(options.validation_fraction * n_demos));
  if (options.validation_fraction > 0 && n_demos >= 2) n_validation = std::max<int64_t>(n_validation, 1);
  n_validation = std::min(n_validation, n_demos - 1);
  std::vector<int64_t> validation(order.begin(), order.begin() + n_validation);
  std::vector<int64_t> training(order.begin() + n_validation, order.end());
  std::sort(validation.begin(), validation.end());
  std::sort(training.begin(), training.end());

  const auto device = parse_device(options.device);
  const auto& all = demos.transitions;
  const auto train_rows = episode_rows(demos, training);
  const auto s = all.obs.index_select(0, train_rows).to(device);
  const auto a = all.actions.index_select(0, train_rows).to(device);
  const auto s_next = all.next_obs.index_select(0, train_rows).to(device);
  report.train_demos = static_cast<int64_t>(training.size());
  report.validation_demos = n_validation;
  report.train_transitions = train_rows.numel();
  report.validation_transitions = all.obs.size(0) - train_rows.numel();

  torch::manual_seed(options.seed);
  auto model_options = options.model;
  model_options.state_dim = demos.state_dim();
  model_options.action_dim = demos.action_dim();
  model_options.validate();
  auto model = naming_out_of_memory("world_model.model.hidden_sizes or world_model.model.ensemble_size",
                                    [&] { return models::DynamicsModel(model_options); });
  model->to(device);
  model->set_normalization_from_transitions(s, a, s_next);
  if (group != nullptr) group->broadcast(model->parameters());  // rank 0's initial weights everywhere
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(options.lr));
  auto generator = at::make_generator<at::CPUGeneratorImpl>(options.seed + 1);

  auto errors_now = [&] {
    model->eval();
    auto train_errors = open_loop_errors(model, demos, training, options.horizons);
    const auto validation_errors = open_loop_errors(model, demos, validation, options.horizons);
    for (size_t i = 0; i < train_errors.size(); ++i) {
      train_errors[i].validation_mse = validation_errors[i].train_mse;
      train_errors[i].validation_copy_mse = validation_errors[i].train_copy_mse;
      train_errors[i].validation_windows = validation_errors[i].train_windows;
    }
    model->train();
    return train_errors;
  };

  int64_t step = 0;
  torch::Tensor loss_sum = torch::zeros({}, torch::TensorOptions().device(device));  // since the last report
  int64_t loss_count = 0;
  auto save = [&] {
    if (checkpoint.path.empty()) return;
    if (group != nullptr) {  // the loss sum since the last report, as every rank will resume it: the ranks' mean
      auto sums = loss_sum.to(torch::kFloat32).reshape({1});
      group->all_reduce_mean({sums});
      loss_sum.fill_(sums.item<double>());
    }
    if (!rank_zero) return;
    torch::serialize::OutputArchive archive, model_archive, optimizer_archive;
    archive.write("magic", torch::tensor(kCheckpointMagic));
    archive.write("counters", torch::tensor({step, loss_count, report.train_transitions}, torch::kLong));
    archive.write("losses", torch::tensor({loss_sum.item<double>(), report.final_loss}, torch::kFloat64));
    archive.write("generator", generator.get_state());
    model->save(model_archive);
    optimizer.save(optimizer_archive);
    archive.write("model", model_archive);
    archive.write("optimizer", optimizer_archive);
    save_archive_atomically(archive, checkpoint.path);
  };
  if (checkpoint.resume) {
    torch::serialize::InputArchive archive, model_archive, optimizer_archive;
    torch::Tensor magic, counters, losses, state;
    try {
      models::load_checked_archive(archive, checkpoint.path);
      archive.read("magic", magic);
      archive.read("counters", counters);
      archive.read("losses", losses);
      archive.read("generator", state);
      archive.read("model", model_archive);
      archive.read("optimizer", optimizer_archive);
    } catch (const models::ZipCheckError& e) {  // our zip check: the first bad entry (docs/reliability.md)
      throw std::runtime_error(fmt::format("train-wm checkpoint {}", e.what()));
    } catch (const std::exception&) {  // c10::Error, and torch::jit::ErrorReport from a damaged code/ record
      throw std::runtime_error(fmt::format("'{}' is missing, corrupt or not a train-wm checkpoint", checkpoint.path));
    }
    if (magic.numel() != 1 || magic.item<int64_t>() != kCheckpointMagic || counters.numel() != 3 || losses.numel() != 2)
      throw std::runtime_error(fmt::format("'{}' is not a train-wm checkpoint", checkpoint.path));
    if (counters[2].item<int64_t>() != report.train_transitions)
      throw std::runtime_error(fmt::format("train-wm checkpoint '{}' was trained on {} transitions, this data and seed "
                                           "give {}: resume with the same --data and seed",
                                           checkpoint.path, counters[2].item<int64_t>(), report.train_transitions));
    try {
      model->load(model_archive);
      optimizer.load(optimizer_archive);
      generator.set_state(state);
    } catch (const c10::Error& e) {
      throw std::runtime_error(fmt::format("train-wm checkpoint '{}' does not match these options: {}", checkpoint.path,
                                           e.what_without_backtrace()));
    }
    step = counters[0].item<int64_t>();
    loss_count = counters[1].item<int64_t>();
    loss_sum.fill_(losses[0].item<double>());
    report.final_loss = losses[1].item<double>();
  }

  std::optional<GradientBuckets> buckets;
  if (group != nullptr) buckets.emplace(*group, model->parameters(), options.bucket_kb * 1024);
  report.buckets = buckets ? buckets->buckets() : 0;
  const auto started = std::chrono::steady_clock::now();
  while (step < options.steps) {
    ++step;
    const auto loss = naming_out_of_memory("world_model.batch or the model sizes", [&] {
      // One global batch, the same on every rank; this rank learns from its slice of it.
      auto index = torch::randint(train_rows.numel(), {options.batch * world_size}, generator,
                                  torch::TensorOptions().dtype(torch::kLong));
      if (group != nullptr) index = index.narrow(0, group->rank() * options.batch, options.batch);
      index = index.to(device);
      auto batch_loss = model->loss(s.index_select(0, index), a.index_select(0, index), s_next.index_select(0, index));
      optimizer.zero_grad();
      batch_loss.backward();
      if (buckets) report.all_reduce_seconds += buckets->finish();  // the all-reduces started during backward
      optimizer.step();
      return batch_loss;
    });
    loss_sum += loss.detach();
    ++loss_count;
    if (step % options.eval_every == 0 || step == options.steps) {
      auto mean_loss = loss_sum.to(torch::kFloat32).reshape({1}) / loss_count;
      if (group != nullptr) group->all_reduce_mean({mean_loss});  // the loss of the global batches
      report.final_loss = mean_loss.item<double>();
      if (!std::isfinite(report.final_loss))
        throw std::runtime_error(fmt::format("train-wm: the loss became {} at step {}: lower lr", report.final_loss, step));
      loss_sum.zero_();
      loss_count = 0;
      if (rank_zero) {
        report.errors = errors_now();
        if (progress) progress(step, report.final_loss, report.errors);
      }
    }
    if (options.checkpoint_every > 0 && step % options.checkpoint_every == 0 && step < options.steps) save();
  }
  report.step_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  save();
  if (report.errors.empty() && rank_zero) report.errors = errors_now();  // resumed at its last step
  model->eval();
  model->to(torch::kCPU);  // world_model.pt loads on any machine; the search moves it to its device
  return model;
}

}  // namespace qwm
