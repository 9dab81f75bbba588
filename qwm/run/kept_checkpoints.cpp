#include "qwm/run/kept_checkpoints.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>
#include <utility>

namespace fs = std::filesystem;

namespace qwm {
namespace {

constexpr const char* kBestBefore = "best-before";  // the best as of latest.pt, while best.pt is newer

// Removes checkpoints/eval-N.pt for every N past `env_steps`.
void remove_evaluations_after(const std::string& run_dir, int64_t env_steps) {
  for (const auto& name : run_checkpoint_names(run_dir))
    if (name.rfind("eval-", 0) == 0 && std::stoll(name.substr(5)) > env_steps) fs::remove(run_checkpoint_path(run_dir, name));
}

// `from` copied over `to` atomically (a reader never sees half a file).
void copy_atomically(const std::string& from, const std::string& to) {
  const std::string temporary = to + ".tmp";
  fs::copy_file(from, temporary, fs::copy_options::overwrite_existing);
  fs::rename(temporary, to);
}

}  // namespace

std::optional<KeptEvaluation> read_kept_evaluation(const std::string& path) {
  if (!fs::exists(path)) return std::nullopt;
  torch::Tensor eval;
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(path);
    archive.read("meta/eval", eval);
  } catch (const std::exception&) {
    throw std::runtime_error(fmt::format("'{}' is not a kept checkpoint with its evaluation (corrupt? delete it)", path));
  }
  const auto values = eval.to(torch::kFloat64).contiguous();
  if (values.numel() != 2) throw std::runtime_error(fmt::format("'{}': meta/eval holds {} values, not 2", path, values.numel()));
  return KeptEvaluation{static_cast<int64_t>(values[0].item<double>()), values[1].item<double>()};
}

KeptCheckpoints::KeptCheckpoints(std::string run_dir, RunKind kind, KeepCheckpoints keep)
    : run_dir_(std::move(run_dir)), kind_(kind), keep_(keep) {}

void KeptCheckpoints::resume_at(int64_t env_steps) {
  remove_evaluations_after(run_dir_, env_steps);
  const auto best_path = run_checkpoint_path(run_dir_, "best"), before_path = run_checkpoint_path(run_dir_, kBestBefore);
  const auto best = read_kept_evaluation(best_path);
  if (!best || best->env_steps > env_steps) {  // best.pt came after latest.pt: back to the best as of it
    if (fs::exists(before_path)) fs::rename(before_path, best_path);
    else fs::remove(best_path);
  }
  fs::remove(before_path);
  best_success_.reset();
  if (const auto kept = read_kept_evaluation(best_path)) best_success_ = kept->success;
}

void KeptCheckpoints::keep(const RunCounters& counters, const RunConfig& config, double success,
                           const WriteBody& write_agent) {
  if (keep_ == KeepCheckpoints::None) return;
  const auto body = [&](torch::serialize::OutputArchive& archive) {
    archive.write("meta/eval", torch::tensor({static_cast<double>(counters.env_steps), success}, torch::kFloat64));
    write_agent(archive);
  };
  if (keeps_every_eval(keep_))
    save_run_checkpoint(run_dir_, kind_, counters, config, body, fmt::format("eval-{}", counters.env_steps));
  if (!keeps_best(keep_) || (best_success_ && success <= *best_success_)) return;  // the earliest of ties stays
  const auto best_path = run_checkpoint_path(run_dir_, "best"), before_path = run_checkpoint_path(run_dir_, kBestBefore);
  if (fs::exists(best_path) && !fs::exists(before_path)) copy_atomically(best_path, before_path);
  save_run_checkpoint(run_dir_, kind_, counters, config, body, "best");
  best_success_ = success;
}

void KeptCheckpoints::checkpointed() {
  if (keeps_best(keep_)) fs::remove(run_checkpoint_path(run_dir_, kBestBefore));
}

}  // namespace qwm
