#include "qwm/results/sweep.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <deque>
#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <thread>

#include "qwm/config.h"
#include "qwm/learning_curves.h"
#include "qwm/replay.h"
#include "qwm/results/result_store.h"
#include "qwm/results/sweep_plan.h"
#include "qwm/run_config.h"
#include "qwm/run_folder.h"
#include "qwm/runtime.h"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace qwm::results {
namespace {

// One child process of the qwm program: stdout to `stdout_path` (or the log), stderr to the log.
class Child {
 public:
  Child(const std::string& program, const std::vector<std::string>& args, const std::string& log,
        const std::string& stdout_path = "") {
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("qwm sweep: cannot start a child process (fork failed)");
    if (pid_ > 0) return;
    const int err = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    const int out = stdout_path.empty() ? err : ::open(stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (err < 0 || out < 0) std::_Exit(126);
    ::dup2(out, STDOUT_FILENO);
    ::dup2(err, STDERR_FILENO);
    std::vector<std::string> words{"qwm"};
    words.insert(words.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& w : words) argv.push_back(w.data());
    argv.push_back(nullptr);
    ::execv(program.c_str(), argv.data());
    std::_Exit(127);
  }
  // The exit status once it ended (0 = success), or nothing while it runs.
  std::optional<int> poll() {
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) != pid_) return std::nullopt;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  int wait() {
    int status = 0;
    ::waitpid(pid_, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  void signal(int number) const { ::kill(pid_, number); }

 private:
  pid_t pid_ = -1;
};

std::string command_output(const std::string& command) {
  std::string out;
  if (FILE* pipe = ::popen(command.c_str(), "r")) {
    char buffer[256];
    while (std::fgets(buffer, sizeof(buffer), pipe)) out += buffer;
    ::pclose(pipe);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
  return out;
}

// HEAD of the repository the sweep runs in, "+dirty" when tracked files differ from it.
std::string repository_commit() {
  const auto head = command_output("git rev-parse HEAD 2>/dev/null");
  if (head.empty()) return "unknown";
  return command_output("git status --porcelain --untracked-files=no 2>/dev/null").empty() ? head : head + "+dirty";
}

double load_average() {
  std::ifstream in("/proc/loadavg");
  double one_minute = 0;
  in >> one_minute;
  return one_minute;
}

std::string utc_now() {
  const std::time_t now = std::time(nullptr);
  char text[32];
  std::strftime(text, sizeof(text), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  return text;
}

std::string host_name() {
  char name[256] = {};
  ::gethostname(name, sizeof(name) - 1);
  return fmt::format("{} ({} cores)", name, std::thread::hardware_concurrency());
}

// The largest env step in a run folder's metrics (0 without one): how far a cell got.
int64_t steps_done(const std::string& run_dir) {
  if (!fs::exists(fs::path(run_dir) / "metrics.csv")) return 0;
  int64_t steps = 0;
  for (const auto& row : read_metrics(run_dir)) steps = std::max(steps, row.env_steps);
  return steps;
}

bool finished_training(const SweepCell& cell) {
  if (!fs::exists(fs::path(cell.run_dir) / "metrics.csv")) return false;
  for (const auto& row : read_metrics(cell.run_dir))
    if (row.metric == "eval_success_rate" && row.env_steps >= cell.env_steps) return true;
  return false;
}

// "demos:<checksum>" of the transitions the run trains on (its demo subset and keys), or of the
// file's bytes when it is no Robomimic file: HDF5 stamps every object with its creation time, so
// two collections of the same seeded demos differ in bytes but not in these.
std::string demo_checksum(const RunConfig& config) {
  const auto& path = config.replay.offline_data;
  try {
    const auto demos = load_robomimic_demos(path, config.replay.filter_key, config.replay.obs_keys);
    const auto& t = demos.transitions;
    std::string bytes;
    for (const auto& part : {t.obs, t.actions, t.rewards, t.next_obs, t.terminals}) {
      const auto c = part.to(torch::kCPU).contiguous();
      bytes.append(static_cast<const char*>(c.data_ptr()), c.nbytes());
    }
    return "demos:" + text_checksum(bytes);
  } catch (const std::runtime_error&) {
    return file_checksum(path);
  }
}

bool has_checkpoint(const SweepCell& cell) { return fs::exists(fs::path(cell.run_dir) / "checkpoints" / "latest.pt"); }



// The world model a searching cell reads: one per task, demos and world-model config, trained by
// the first cell that needs it.
std::string world_model_folder(const SweepCell& cell, RunConfig config, const std::string& study_runs) {
  config.world_model.path.clear();
  const auto key = text_checksum(config.replay.offline_data + "|" + config.replay.filter_key + "|" +
                                 fmt::format("{}", fmt::join(config.replay.obs_keys, ",")) + "|" +
                                 config::dump(config::describer(config.world_model)));
  return (fs::path(study_runs) / "world-models" / fmt::format("{}-{}", cell.task, key.substr(8, 8))).string();
}

// What a cell still needs before it can train: a command that makes it (run as a child, in a
// slot), the file it makes, and its log.
struct InputJob {
  std::vector<std::string> args;
  std::string target, log;
};

// data/<task>_<quality>.hdf5: `qwm collect` writes it when it is missing.
InputJob demos_job(const SweepPlan& plan, const SweepCell& cell, const std::string& path, const std::string& log) {
  const auto stem = fs::path(path).stem().string();
  const auto quality = stem.substr(stem.rfind('_') + 1);
  if (stem != cell.task + "_" + quality || (quality != "ph" && quality != "mh"))
    throw std::runtime_error(fmt::format("demos '{}' are missing and not named data/<task>_<ph|mh>.hdf5, so the "
                                         "sweep cannot make them: make them first (qwm collect)", path));
  if (!fs::path(path).parent_path().empty()) fs::create_directories(fs::path(path).parent_path());
  return {{"collect", "--task", cell.task, "--quality", quality, "--episodes", std::to_string(plan.demo_episodes),
           "--out", path},
          path, log};
}

InputJob world_model_job(const SweepPlan& plan, const SweepCell& cell, const RunConfig& config,
                         const std::string& folder, const std::string& log) {
  fs::create_directories(folder);
  std::vector<std::string> args{"train-wm", "--data", config.replay.offline_data, "--steps",
                                std::to_string(plan.world_model_steps)};
  if (fs::exists(fs::path(folder) / "checkpoint.pt")) args.push_back("--resume");
  else
    for (const auto& file : cell.config_files) args.insert(args.end(), {"--config", file});
  args.insert(args.end(), {"world_model.eval_every=1000", "--out", folder});
  return {args, (fs::path(folder) / "world_model.pt").string(), log};
}

// The first input the cell lacks; with none, a searching cell is pointed at its world model.
std::optional<InputJob> missing_input(const SweepOptions& o, const SweepPlan& plan, SweepCell& cell) {
  const auto study_runs = (fs::path(o.runs_root) / plan.study).string();
  fs::create_directories(study_runs);
  const auto log = (fs::path(study_runs) / "inputs.log").string();
  const auto config = load_run_config(cell.config_files, cell.overrides);
  const auto& data = config.replay.offline_data;
  if (!data.empty() && !fs::exists(data)) return demos_job(plan, cell, data, log);
  if (config.search.at == SearchAt::None || config.world_model.path.empty()) return std::nullopt;
  const auto folder = world_model_folder(cell, config, study_runs);
  const auto path = (fs::path(folder) / "world_model.pt").string();
  if (!fs::exists(path)) return world_model_job(plan, cell, config, folder, log);
  cell.overrides.push_back("world_model.path=" + path);
  return std::nullopt;
}



// A cell while the sweep holds it: its child, and the load seen while it ran.
// A slot while the sweep holds it: a cell's training or final evaluation, or an input being made
// (for `cell`, which waits in the queue, as may others that need the same input).
struct Running {
  SweepCell cell;
  enum class Phase { Input, Train, FinalEval } phase = Phase::Train;
  std::string input;  // Phase::Input: the file being made
  std::unique_ptr<Child> child;
  Clock::time_point eval_started;
  double load_sum = 0, load_max = 0;
  int load_samples = 0;
  std::string log() const { return cell.run_dir + ".log"; }
  std::string final_json() const { return (fs::path(cell.run_dir) / "final_eval.json").string(); }
};

class Sweep {
 public:
  Sweep(SweepOptions options, SweepPlan plan)
      : o_(std::move(options)), plan_(std::move(plan)), commit_(repository_commit()), started_(Clock::now()) {}

  SweepSummary run();

 private:
  std::string result_file(const SweepCell& c) const { return result_path(o_.store, plan_.study, c.task, c.system, c.seed); }
  double expected_seconds(const SweepCell& cell) const;
  bool past_deadline() const {
    return stop_requested() || (o_.stop_after_seconds > 0 && seconds_since_start() >= o_.stop_after_seconds);
  }
  double seconds_since_start() const { return std::chrono::duration<double>(Clock::now() - started_).count(); }
  std::deque<SweepCell> pending_cells();
  void fill_slots(std::deque<SweepCell>& pending);
  void start_input(const InputJob& job, const SweepCell& cell);
  void start_training(SweepCell cell);
  void advance(Running& r, int status);
  void record(Running& r);
  void stop_all();
  // A cell that cannot go on: said, counted as failed, left for the next sweep.
  void fail(const SweepCell& cell, const std::string& why) {
    fmt::print("{}  FAILED   {}: {}\n", utc_now(), cell.run_dir, why);
    ++summary_.failed;
    left_.push_back(cell.run_dir);
  }

  SweepOptions o_;
  SweepPlan plan_;
  std::string commit_;
  Clock::time_point started_, stop_sent_;
  bool stopping_ = false;
  std::vector<RunResult> measured_;
  std::vector<std::unique_ptr<Running>> running_;
  std::vector<std::string> left_;
  std::set<std::string> making_, failed_inputs_;  // inputs being made, and those that could not be
  SweepSummary summary_;
};

// From the store's finished runs of the same task and system (seconds per env step), else the plan.
double Sweep::expected_seconds(const SweepCell& cell) const {
  double per_step = 0;
  int runs = 0;
  for (const auto& r : measured_)
    if (r.task == cell.task && r.system == cell.system && r.env_steps > 0) {
      per_step += r.wall_seconds / static_cast<double>(r.env_steps);
      ++runs;
    }
  const double remaining = static_cast<double>(cell.env_steps - std::min(cell.env_steps, steps_done(cell.run_dir)));
  if (runs > 0) return per_step / runs * remaining;
  return cell.minutes * 60 * remaining / static_cast<double>(cell.env_steps);
}

std::deque<SweepCell> Sweep::pending_cells() {
  std::deque<SweepCell> pending;
  for (auto& cell : expand_plan(plan_, o_.runs_root)) {
    ++summary_.cells;
    if (has_result(result_file(cell))) {
      ++summary_.done_before;
      fmt::print("  done     {}\n", result_file(cell));
      continue;
    }
    fmt::print("  {} {} (about {:.0f} min)\n", has_checkpoint(cell) ? fmt::format("resume   {} at {} steps:", cell.run_dir, steps_done(cell.run_dir)) : fmt::format("to run   {}:", cell.run_dir),
               fmt::format("{} steps", cell.env_steps), expected_seconds(cell) / 60);
    pending.push_back(std::move(cell));
  }
  return pending;
}

// Starts what fits in the free slots, in plan order: a cell whose inputs exist, or the making of
// an input a cell lacks (cells waiting for an input being made are passed over).
void Sweep::fill_slots(std::deque<SweepCell>& pending) {
  for (auto it = pending.begin(); it != pending.end() && static_cast<int>(running_.size()) < o_.slots && !past_deadline();) {
    auto& cell = *it;
    const double deadline_left = o_.stop_after_seconds - seconds_since_start();
    std::string failure;
    std::optional<InputJob> job;
    if (o_.stop_after_seconds > 0 && expected_seconds(cell) > deadline_left) {
      fmt::print("{}  not started {}: about {:.0f} min, {:.0f} min left before the deadline\n", utc_now(), cell.run_dir,
                 expected_seconds(cell) / 60, deadline_left / 60);
      left_.push_back(cell.run_dir);
      it = pending.erase(it);
      continue;
    }
    try {
      job = missing_input(o_, plan_, cell);
    } catch (const std::exception& e) {
      failure = e.what();
    }
    if (job && failed_inputs_.count(job->target)) failure = fmt::format("its input {} could not be made", job->target);
    if (!failure.empty()) {
      fail(cell, failure);
      it = pending.erase(it);
      continue;
    }
    if (job) {
      if (!making_.count(job->target)) start_input(*job, cell);
      ++it;
      continue;
    }
    start_training(std::move(cell));
    it = pending.erase(it);
  }
}

void Sweep::start_input(const InputJob& job, const SweepCell& cell) {
  auto r = std::make_unique<Running>();
  r->cell = cell;
  r->phase = Running::Phase::Input;
  r->input = job.target;
  std::vector<std::string> args{"--threads", std::to_string(o_.threads)};
  args.insert(args.end(), job.args.begin(), job.args.end());
  fmt::print("{}  make     {} (log {})\n", utc_now(), job.target, job.log);
  r->child = std::make_unique<Child>(o_.program, args, job.log);
  making_.insert(job.target);
  running_.push_back(std::move(r));
}

void Sweep::start_training(SweepCell cell) {
  auto r = std::make_unique<Running>();
  r->cell = std::move(cell);
  std::vector<std::string> args{"--threads", std::to_string(o_.threads), "train"};
  if (has_checkpoint(r->cell)) {
    args.insert(args.end(), {"--resume", r->cell.run_dir});
  } else {
    if (fs::exists(r->cell.run_dir)) fs::remove_all(r->cell.run_dir);  // a start that left no checkpoint
    for (const auto& file : r->cell.config_files) args.insert(args.end(), {"--config", file});
    args.insert(args.end(), r->cell.overrides.begin(), r->cell.overrides.end());
  }
  fmt::print("{}  start    {} (log {})\n", utc_now(), r->cell.run_dir, r->log());
  r->child = std::make_unique<Child>(o_.program, args, r->log());
  running_.push_back(std::move(r));
}

// A child ended: a finished training goes on to its final evaluation, a final evaluation to the store.
void Sweep::advance(Running& r, int status) {
  const auto& cell = r.cell;
  if (r.phase == Running::Phase::Input) {
    r.child.reset();
    making_.erase(r.input);
    if (status == 0 || stopping_) return;
    fmt::print("{}  FAILED   making {} (exit {}; see runs/{}/inputs.log)\n", utc_now(), r.input, status, plan_.study);
    failed_inputs_.insert(r.input);
    return;
  }
  if (r.phase == Running::Phase::Train && status == 0 && finished_training(cell) && !stopping_) {
    r.phase = Running::Phase::FinalEval;
    r.eval_started = Clock::now();
    r.child = std::make_unique<Child>(
        o_.program,
        std::vector<std::string>{"--threads", std::to_string(o_.threads), "eval", "--run", cell.run_dir, "--episodes",
                                 std::to_string(plan_.final_episodes), "--seed", std::to_string(plan_.final_seed), "--json"},
        r.log(), r.final_json());
    return;
  }
  r.child.reset();
  if (r.phase == Running::Phase::FinalEval && status == 0) {
    try {
      return record(r);
    } catch (const std::exception& e) {
      fail(cell, fmt::format("its result could not be written: {}", e.what()));
      return;
    }
  }
  const bool stopped = stopping_ && has_checkpoint(cell);
  fmt::print("{}  {} {} ({}; see {})\n", utc_now(), stopped ? "stopped " : "FAILED  ", cell.run_dir,
             stopped ? fmt::format("at {} of {} steps, resumable", steps_done(cell.run_dir), cell.env_steps)
                     : fmt::format("exit {}", status), r.log());
  if (!stopped) ++summary_.failed;
  left_.push_back(cell.run_dir);
}

void Sweep::record(Running& r) {
  const auto& cell = r.cell;
  std::ifstream json_in(r.final_json());
  const auto eval = nlohmann::json::parse(json_in);
  RunResult result;
  result.study = plan_.study;
  result.task = cell.task;
  result.system = cell.system;
  result.seed = cell.seed;
  result.commit = commit_;
  std::ifstream config_in(fs::path(cell.run_dir) / "config.yaml");
  result.config.assign(std::istreambuf_iterator<char>(config_in), {});
  const auto config = load_run_config_for_resume(cell.run_dir, {});
  if (!config.replay.offline_data.empty()) result.data = {config.replay.offline_data, demo_checksum(config)};
  if (config.search.at != SearchAt::None && !config.world_model.path.empty())
    result.world_model = {config.world_model.path, file_checksum(config.world_model.path)};
  result.env_steps = cell.env_steps;
  result.curve = read_eval_curve(cell.run_dir, static_cast<int>(plan_.eval_episodes));
  auto& e = result.final_eval.result;
  e.episodes = eval.at("episodes");
  e.successes = eval.at("successes");
  e.success_rate = eval.at("success_rate");
  e.wilson_low = eval.at("wilson").at(0);
  e.wilson_high = eval.at("wilson").at(1);
  e.mean_length = eval.at("mean_length");
  e.episode_success = eval.at("episode_success").get<std::vector<int>>();
  result.final_eval.seed = static_cast<uint64_t>(plan_.final_seed);
  result.wall_seconds = training_wall_seconds(cell.run_dir) +
                        std::chrono::duration<double>(Clock::now() - r.eval_started).count();
  result.load_mean = r.load_samples > 0 ? r.load_sum / r.load_samples : 0;
  result.load_max = r.load_max;
  result.slots = o_.slots;
  result.threads = o_.threads;
  result.finished_at = utc_now();
  result.host = host_name();
  write_result(result_file(cell), result);
  measured_.push_back(result);
  ++summary_.finished;
  fmt::print("{}  finished {}: final {}/{} = {:.3f} [{:.3f}, {:.3f}] -> {}\n", utc_now(), cell.run_dir, e.successes,
             e.episodes, e.success_rate, e.wilson_low, e.wilson_high, result_file(cell));
}

// Trainings checkpoint at their next episode end and stop; a final evaluation is cut (it is rerun).
void Sweep::stop_all() {
  stopping_ = true;
  stop_sent_ = Clock::now();
  for (auto& r : running_) r->child->signal(r->phase == Running::Phase::FinalEval ? SIGKILL : SIGTERM);
  if (!running_.empty()) fmt::print("{}  deadline: asked {} running cell(s) to checkpoint and stop\n", utc_now(), running_.size());
}

SweepSummary Sweep::run() {
  measured_ = read_study(o_.store, plan_.study);
  fmt::print("plan {} (study {}): commit {}\n", o_.plan_path, plan_.study, commit_);
  auto pending = pending_cells();
  if (o_.dry_run) {
    summary_.left = static_cast<int>(pending.size());
    return summary_;
  }
  while (!pending.empty() || !running_.empty()) {
    const double load = load_average();
    for (auto& r : running_) {
      r->load_sum += load;
      r->load_max = std::max(r->load_max, load);
      ++r->load_samples;
    }
    fill_slots(pending);
    if (past_deadline() && !stopping_) stop_all();
    if (stopping_ && std::chrono::duration<double>(Clock::now() - stop_sent_).count() > o_.grace_seconds)
      for (auto& r : running_) r->child->signal(SIGKILL);
    for (auto& r : running_)
      if (const auto status = r->child->poll()) advance(*r, *status);
    running_.erase(std::remove_if(running_.begin(), running_.end(), [](const auto& r) { return !r->child; }),
                   running_.end());
    if (past_deadline())
      for (; !pending.empty(); pending.pop_front()) left_.push_back(pending.front().run_dir);
    std::fflush(stdout);
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  summary_.left = static_cast<int>(left_.size());
  for (const auto& dir : left_) fmt::print("  left     {}\n", dir);
  return summary_;
}

}  // namespace

SweepSummary run_sweep(const SweepOptions& options) {
  if (options.slots < 1 || options.threads < 1) throw std::invalid_argument("qwm sweep: --slots and --threads must be at least 1");
  auto plan = load_plan(options.plan_path);
  if (!options.dry_run) stop_on_signals();
  return Sweep(options, std::move(plan)).run();
}

}  // namespace qwm::results
