// qwm bench train: env steps/s of short QWM-RLPD and QWM-EXPO runs on Lift with the cpu profile,
// the training loop with train.num_envs and train.overlap against the one-env serial loop, in one
// invocation (docs/performance.md, "Training loop").
//
// Both loops train the same config from the same 10 scripted demos, with an untrained world model
// of the profile's size (its weights do not change the cost of a search) and no evaluation, so the
// time is collection, search and learning only.
#ifdef QWM_BUILD_BENCH
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "envs/experts/expert.h"
#include "models/checkpoint.h"
#include "models/dynamics_model.h"
#include "qwm/runtime.h"
#include "qwm/trainer.h"
#include "tools/bench_dtypes.h"
#include "tools/command_registry.h"

namespace fs = std::filesystem;

namespace {

struct BenchTrainOptions {
  bool json = false;
  int64_t env_steps = 1500;
  int64_t start_steps = 300;   // the profile's 2000 would leave most of a short run without updates
  int64_t num_envs = 4;        // the new loop's envs
  bool overlap = true;         // the new loop's overlap
  int demos = 10;
  std::string configs = "configs";  // the repository's configs/ folder
  std::vector<std::string> agents{"qwm-rlpd", "qwm-expo"};
  std::vector<std::string> dtypes{"float32"};  // compute.dtype, each timed after the one before
};

// `episodes` scripted Lift demos as transitions of the config's observation keys.
qwm::Batch lift_demos(int episodes, const std::vector<std::string>& obs_keys) {
  std::vector<std::vector<float>> obs, actions, next_obs;
  std::vector<float> rewards, terminals;
  auto env = qwm::make_task_env("lift", 0);
  for (int i = 0; i < episodes; ++i) {
    auto expert = qwm::envs::make_expert("lift", "ph", static_cast<uint64_t>(i));
    qwm::envs::run_expert_episode(*env, *expert, static_cast<uint64_t>(i),
                                  [&](const qwm::envs::Observation& before, const std::vector<double>& action,
                                      const qwm::envs::StepResult& result) {
                                    if (result.unstable) return;
                                    obs.push_back(qwm::observation_vector(before, obs_keys));
                                    actions.emplace_back(action.begin(), action.end());
                                    next_obs.push_back(qwm::observation_vector(result.obs, obs_keys));
                                    rewards.push_back(static_cast<float>(result.reward));
                                    terminals.push_back(result.terminated ? 1.f : 0.f);
                                  });
  }
  return {qwm::stack_rows(obs), qwm::stack_rows(actions), torch::tensor(rewards), qwm::stack_rows(next_obs),
          torch::tensor(terminals)};
}

struct LoopSpeed {
  double env_steps_per_s = 0, seconds = 0;
  int64_t env_steps = 0, updates = 0;
};

LoopSpeed time_loop(qwm::RunConfig config, const qwm::Batch& demos, int64_t num_envs, bool overlap) {
  config.train.num_envs = num_envs;
  config.train.overlap = overlap;
  config.name = fmt::format("{}-e{}-{}-{}", config.agent, num_envs, overlap ? "overlap" : "serial",
                            c10::toString(config.compute.dtype));
  fs::remove_all(fs::path(config.runs_dir) / config.name);
  qwm::TrainOptions options;
  options.demos = demos;
  const auto start = std::chrono::steady_clock::now();
  const auto summary = qwm::train(config, options);
  LoopSpeed speed;
  speed.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  speed.env_steps = summary.env_steps;
  speed.updates = summary.updates;
  speed.env_steps_per_s = static_cast<double>(summary.env_steps) / speed.seconds;
  return speed;
}

// Both loops of one agent's config: the new loop's row; with --num-envs 1 --overlap false the
// new loop is the serial one, timed once.
nlohmann::json time_both_loops(const qwm::RunConfig& config, const qwm::Batch& demos, const BenchTrainOptions& o,
                               const std::string& name, const std::string& dtype) {
  const auto baseline = time_loop(config, demos, 1, false);
  const bool same_loop = o.num_envs == 1 && !o.overlap;
  const auto loop = same_loop ? baseline : time_loop(config, demos, o.num_envs, o.overlap);
  if (!o.json)
    std::cout << fmt::format("{:<32} {:<8} {:7.1f} env steps/s  vs one env, serial: {:7.1f}  = {:.2f}x  (UTD {}, {} / {} updates)\n",
                             name, dtype, loop.env_steps_per_s, baseline.env_steps_per_s,
                             loop.env_steps_per_s / baseline.env_steps_per_s, config.train.utd, loop.updates,
                             baseline.updates);
  return {{"name", name},
          {"dtype", dtype},
          {"env_steps_per_s", loop.env_steps_per_s},
          {"baseline_env_steps_per_s", baseline.env_steps_per_s},
          {"speedup", loop.env_steps_per_s / baseline.env_steps_per_s},
          {"env_steps", loop.env_steps},
          {"updates", loop.updates},
          {"baseline_updates", baseline.updates},
          {"utd", config.train.utd}};
}

void run_bench_train(const BenchTrainOptions& o) {
  const std::vector<c10::ScalarType> dtypes = qwm::bench::parse_compute_dtypes("train", o.dtypes);
  const fs::path scratch = fs::temp_directory_path() / fmt::format("qwm-bench-train-{}", ::getpid());
  fs::create_directories(scratch);
  nlohmann::json cases = nlohmann::json::array();
  for (const auto& agent : o.agents) {
    const fs::path base = fs::path(o.configs) / agent / "lift.yaml", profile = fs::path(o.configs) / "profiles/cpu.yaml";
    if (!fs::exists(base) || !fs::exists(profile))
      throw std::runtime_error(fmt::format("bench train needs {} and {}: run it from the repository root or pass --configs",
                                           base.string(), profile.string()));
    auto config = qwm::load_run_config({base.string(), profile.string()}, {});
    config.runs_dir = scratch.string();
    config.replay.offline_data.clear();
    config.train.env_steps = o.env_steps;
    config.train.start_steps = o.start_steps;
    config.train.eval_every = o.env_steps + 1;  // no evaluation inside the timed run
    config.train.checkpoint_every = 0;
    config.train.progress = false;
    auto model_options = config.world_model.model;
    model_options.state_dim = static_cast<int64_t>(
        qwm::observation_vector(qwm::make_task_env("lift", 0)->reset(0), config.replay.obs_keys).size());
    model_options.action_dim = 7;
    const std::string world_model = (scratch / (agent + "-world_model.pt")).string();
    qwm::models::save_model(qwm::models::DynamicsModel(model_options), world_model);
    config.world_model.path = world_model;
    const auto demos = lift_demos(o.demos, config.replay.obs_keys);

    const std::string name = fmt::format("{}-lift-cpu-e{}{}", agent, o.num_envs, o.overlap ? "-overlap" : "");
    nlohmann::json first;
    for (size_t d = 0; d < dtypes.size(); ++d) {
      config.compute.dtype = dtypes[d];
      nlohmann::json row = time_both_loops(config, demos, o, name, o.dtypes[d]);
      if (d == 0) first = row;
      // Each dtype against the first, for both loops (docs/performance.md, "Training loop").
      row["speedup_vs_first"] = row["env_steps_per_s"].get<double>() / first["env_steps_per_s"].get<double>();
      row["baseline_speedup_vs_first"] =
          row["baseline_env_steps_per_s"].get<double>() / first["baseline_env_steps_per_s"].get<double>();
      if (d > 0 && !o.json)
        std::cout << fmt::format("{:<32} {} / {}: {:.2f}x env steps/s (serial loop {:.2f}x)\n", name, o.dtypes[d],
                                 o.dtypes[0], row["speedup_vs_first"].get<double>(),
                                 row["baseline_speedup_vs_first"].get<double>());
      cases.push_back(row);
    }
  }
  fs::remove_all(scratch);
  if (o.json) {
    nlohmann::json out{{"cases", cases},
                       {"baseline_threads", qwm::thread_count()},
                       {"blas", qwm::loaded_blas_library()},
                       {"env_steps", o.env_steps},
                       {"dtypes", o.dtypes},
                       {"start_steps", o.start_steps}};
    std::cout << out.dump(2) << "\n";
  }
}

qwm::cli::Command bench_train_command(
    "bench train",
    "env steps/s of short QWM-RLPD and QWM-EXPO Lift runs (cpu profile): train.num_envs + train.overlap vs the serial loop",
    [](CLI::App& cmd) {
      auto o = std::make_shared<BenchTrainOptions>();
      cmd.add_option("--env-steps", o->env_steps, "env steps of each timed run")->capture_default_str()->check(CLI::Range(10, 10'000'000));
      cmd.add_option("--start-steps", o->start_steps, "env steps before the first update")->capture_default_str()->check(CLI::NonNegativeNumber);
      cmd.add_option("--num-envs", o->num_envs, "train.num_envs of the new loop")->capture_default_str()->check(CLI::Range(1, 256));
      cmd.add_option("--overlap", o->overlap, "train.overlap of the new loop")->capture_default_str();
      cmd.add_option("--demos", o->demos, "scripted Lift demos in the offline replay")->capture_default_str()->check(CLI::Range(1, 1000));
      cmd.add_option("--configs", o->configs, "the configs/ folder (qwm-rlpd/lift.yaml, profiles/cpu.yaml)")->capture_default_str();
      cmd.add_option("--agents", o->agents, "config folders to time")->delimiter(',')->capture_default_str();
      qwm::bench::add_dtypes_option(cmd, o->dtypes, "timed one after the other per agent, each against the first");
      cmd.add_flag("--json", o->json, "print JSON");
      cmd.callback([o] { run_bench_train(*o); });
    });

}  // namespace
#endif  // QWM_BUILD_BENCH
