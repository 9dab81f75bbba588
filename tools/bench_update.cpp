// qwm bench update: one critic-ensemble TD update (EXPO/RLPD sizes): the agents' CriticTrainer in
// float32 and in bfloat16 mixed precision (compute.dtype), the same stacked ensemble through
// autograd and torch::optim::Adam, and the same math done by E separate MLP modules in a loop,
// plus one large sgemm and one bf16 GEMM as the machine's matmul ceilings (docs/performance.md,
// "Critic update" and "bfloat16 critic update").
#ifdef QWM_BUILD_BENCH
#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>


#include <algorithm>
#include <array>
#include <cstdio>
#include <chrono>
#include <functional>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"
#include "models/critic_trainer.h"
#include "models/gaussian_actor.h"
#include "models/mlp.h"
#include "models/module_utils.h"
#include "qwm/runtime.h"
#include "tools/bench_dtypes.h"
#include "tools/command_registry.h"

namespace qwm::models {
namespace {

struct BenchOptions {
  bool json = false;
  int iters = 20;          // timed updates per round and variant, in one block
  int rounds = 2;          // rounds x iters updates per variant, each timed on its own
  int64_t state_dim = 19;  // lift; 19..44 across the Robomimic tasks
  int64_t action_dim = 7;
  int64_t batch = 256;
  int64_t ensemble = 10;
  int64_t hidden = 256;
  int64_t layers = 3;
  int64_t actor_hidden = 256;
  int64_t sgemm_size = 2048;
  uint64_t seed = 0;
  std::vector<std::string> cases{"paper", "cpu"};  // paper | cpu | custom (the size flags)
  std::vector<std::string> dtypes{"float32", "bfloat16"};  // CriticTrainer's compute dtypes, timed in turns
  bool compare_eager = false;
  bool phases = false;     // also time the phases of the CriticTrainer update (and of the eager one)
  std::string python = "/usr/bin/python3";  // Debian's, with python3-torch
  std::string eager_script = "tools/bench_update_eager.py";
};

// The sizes of a named case: paper (EXPO's critic, 10 x 256 x 3, actor 256 x 2) or the cpu
// profile's (5 x 128 x 2, actor 128 x 2); custom keeps the flags.
BenchOptions case_sizes(BenchOptions o, const std::string& name) {
  if (name == "paper") {
    o.ensemble = 10, o.hidden = 256, o.layers = 3, o.actor_hidden = 256;
  } else if (name == "cpu") {
    o.ensemble = 5, o.hidden = 128, o.layers = 2, o.actor_hidden = 128;
  } else if (name != "custom") {
    throw std::invalid_argument(fmt::format("bench update: --cases has '{}': use paper, cpu or custom", name));
  }
  return o;
}

constexpr double kGamma = 0.99;
constexpr double kTau = 0.005;
constexpr double kLearningRate = 3e-4;

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// One batch of transitions; several are cycled so no update sees the same tensors twice in a row.
struct Batch {
  torch::Tensor s, a, r, s_next, done;
};

std::vector<Batch> make_batches(const BenchOptions& o, int count) {
  std::vector<Batch> batches;
  for (int i = 0; i < count; ++i)
    batches.push_back({torch::randn({o.batch, o.state_dim}),
                       torch::rand({o.batch, o.action_dim}) * 2 - 1, torch::rand({o.batch}),
                       torch::randn({o.batch, o.state_dim}),
                       (torch::rand({o.batch}) < 0.05).to(torch::kFloat)});
  return batches;
}

// 2 * in * out summed over the layers of one member: forward FLOPs per input row.
double member_flops_per_row(int64_t in, int64_t hidden, int64_t layers, int64_t out) {
  double flops = 0.0;
  int64_t width = in;
  for (int64_t l = 0; l < layers; ++l) {
    flops += 2.0 * width * hidden;
    width = hidden;
  }
  return flops + 2.0 * width * out;
}

// The TD target of every variant: a' from the actor at s', the min of 2 random target members.
torch::Tensor td_target(const Batch& b, GaussianActor& actor, CriticEnsemble& target, at::Generator& generator) {
  torch::NoGradGuard no_grad;
  const torch::Tensor a_next = actor->sample(b.s_next, 1, generator).actions.squeeze(1);
  const torch::Tensor q_next = target->min_of_random_subset(b.s_next, a_next, 2, generator);
  return b.r + kGamma * (1 - b.done) * q_next;
}

CriticEnsemble make_critic(const BenchOptions& o) {
  CriticEnsembleOptions c;
  c.state_dim = o.state_dim;
  c.action_dim = o.action_dim;
  c.ensemble_size = o.ensemble;
  c.hidden_sizes.assign(o.layers, o.hidden);
  return CriticEnsemble(c);
}

// The agents' update (models::CriticTrainer): MSE over all E members with the hand-written
// backward, one Adam over the flat parameters, Polyak as one lerp.
struct StackedUpdate {
  CriticEnsemble online{nullptr}, target{nullptr};
  std::unique_ptr<CriticTrainer> trainer;

  StackedUpdate(const BenchOptions& o, c10::ScalarType dtype) : online(make_critic(o)), target(online->clone_target()) {
    trainer = std::make_unique<CriticTrainer>(online, target, torch::optim::AdamOptions(kLearningRate), dtype);
  }

  void step(const Batch& b, GaussianActor& actor, at::Generator& generator) {
    trainer->step(b.s, b.a, td_target(b, actor, target, generator), kTau);
  }

  // The same update, each phase timed: milliseconds of the target, the gradients, Adam + Polyak.
  std::array<double, 3> timed_step(const Batch& b, GaussianActor& actor, at::Generator& generator) {
    auto start = std::chrono::steady_clock::now();
    std::array<double, 3> ms{};
    const auto lap = [&](double& into) {
      into = 1000 * seconds_since(start);
      start = std::chrono::steady_clock::now();
    };
    const torch::Tensor y = td_target(b, actor, target, generator);
    lap(ms[0]);
    trainer->compute_gradients(b.s, b.a, y);
    lap(ms[1]);
    trainer->apply(kTau);
    lap(ms[2]);
    return ms;
  }
};

// The same stacked ensemble trained the plain LibTorch way: autograd, torch::optim::Adam over the
// parameters one by one, polyak_update (the update before CriticTrainer).
struct AutogradUpdate {
  CriticEnsemble online{nullptr}, target{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer;

  AutogradUpdate(const BenchOptions& o) : online(make_critic(o)), target(online->clone_target()) {
    optimizer = std::make_unique<torch::optim::Adam>(online->parameters(),
                                                     torch::optim::AdamOptions(kLearningRate));
  }

  void step(const Batch& b, GaussianActor& actor, at::Generator& generator) {
    const torch::Tensor y = td_target(b, actor, target, generator);
    const torch::Tensor loss = (online->forward(b.s, b.a) - y.unsqueeze(0)).square().mean();
    optimizer->zero_grad();
    loss.backward();
    optimizer->step();
    polyak_update(*target, *online, kTau);
  }
};

// The same math with E separate MLP modules (and E target copies) in a loop.
struct LoopUpdate {
  std::vector<MLP> online, target;
  std::unique_ptr<torch::optim::Adam> optimizer;

  LoopUpdate(const BenchOptions& o) {
    MLPOptions m;
    m.input_dim = o.state_dim + o.action_dim;
    m.hidden_sizes.assign(o.layers, o.hidden);
    m.output_dim = 1;
    m.layer_norm = true;
    std::vector<torch::Tensor> params;
    for (int64_t e = 0; e < o.ensemble; ++e) {
      online.emplace_back(m);
      target.push_back(deep_copy(online.back()));
      set_requires_grad(*target.back(), false);
      for (const auto& p : online.back()->parameters()) params.push_back(p);
    }
    optimizer = std::make_unique<torch::optim::Adam>(params, torch::optim::AdamOptions(kLearningRate));
  }

  void step(const Batch& b, GaussianActor& actor, at::Generator& generator) {
    const int64_t members = static_cast<int64_t>(online.size());
    torch::Tensor y;
    {
      torch::NoGradGuard no_grad;
      const torch::Tensor a_next = actor->sample(b.s_next, 1, generator).actions.squeeze(1);
      const torch::Tensor next_input = torch::cat({b.s_next, a_next}, -1);
      const torch::Tensor chosen = random_subset(members, 2, torch::kCPU, generator);
      const int64_t first = chosen[0].item<int64_t>(), second = chosen[1].item<int64_t>();
      const torch::Tensor q_next = torch::min(target[first]->forward(next_input),
                                              target[second]->forward(next_input)).squeeze(-1);
      y = b.r + kGamma * (1 - b.done) * q_next;
    }
    const torch::Tensor input = torch::cat({b.s, b.a}, -1);
    std::vector<torch::Tensor> q;
    for (auto& critic : online) q.push_back(critic->forward(input).squeeze(-1));
    const torch::Tensor loss = (torch::stack(q) - y.unsqueeze(0)).square().mean();
    optimizer->zero_grad();
    loss.backward();
    optimizer->step();
    for (int64_t e = 0; e < members; ++e) polyak_update(*target[e], *online[e], kTau);
  }
};

// Seconds of every single update of each variant. The variants take turns in blocks of `iters`
// updates, `rounds` times, so that load from other processes on a shared machine hits them alike
// while each block runs with its own weights and Adam state in the caches.
std::vector<std::vector<double>> time_in_turns(const std::vector<std::function<void(int)>>& variants, int iters,
                                               int rounds) {
  for (int i = 0; i < 3; ++i)   // warm-up: allocator, BLAS buffers, Adam state
    for (const auto& variant : variants) variant(i);
  std::vector<std::vector<double>> seconds(variants.size());
  for (int round = 0; round < rounds; ++round)
    for (size_t v = 0; v < variants.size(); ++v)
      for (int i = 0; i < iters; ++i) {
        const auto start = std::chrono::steady_clock::now();
        variants[v](round * iters + i);
        seconds[v].push_back(seconds_since(start));
      }
  return seconds;
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

double minimum(const std::vector<double>& values) {
  return *std::min_element(values.begin(), values.end());
}

double sgemm_gflops(int64_t n, int rounds) {
  const torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n});
  torch::Tensor c = torch::empty({n, n});
  torch::mm_out(c, a, b);   // warm-up (BLAS initialisation, page faults)
  double best_seconds = 1e30;
  for (int round = 0; round < std::max(rounds, 2); ++round) {
    const auto start = std::chrono::steady_clock::now();
    torch::mm_out(c, a, b);
    best_seconds = std::min(best_seconds, seconds_since(start));
  }
  return 2.0 * n * n * n / best_seconds / 1e9;
}

// The bf16 GEMM ceiling: a batched bf16 matmul at the paper ensemble's shape (10 x 256 x 256 x 256;
// oneDNN where LibTorch has it), best of `rounds`.
double bf16_bmm_gflops(int rounds) {
  const torch::Tensor a = torch::randn({10, 256, 256}).to(torch::kBFloat16);
  const torch::Tensor b = torch::randn({10, 256, 256}).to(torch::kBFloat16);
  torch::Tensor c = torch::bmm(a, b);  // warm-up
  double best_seconds = 1e30;
  for (int round = 0; round < std::max(rounds, 2) * 10; ++round) {
    const auto start = std::chrono::steady_clock::now();
    at::bmm_out(c, a, b);
    best_seconds = std::min(best_seconds, seconds_since(start));
  }
  return 2.0 * 10 * 256 * 256 * 256 / best_seconds / 1e9;
}

// The eager script's report (updates_per_s, best_updates_per_s, with --phases the phase medians)
// for the sizes of `o`, as installed or with glibc's allocator tuned the way `qwm` tunes its own
// (qwm/runtime.h).
nlohmann::json eager_report(const BenchOptions& o, bool tuned_allocator, bool bf16) {
  const std::string environment = tuned_allocator ? "env MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824"
                                                  : "env -u MALLOC_MMAP_MAX_ -u MALLOC_TRIM_THRESHOLD_";
  const std::string command = fmt::format(
      "{} '{}' '{}' --json --ensemble {} --hidden {} --layers {} --actor-hidden {} --batch {} --state-dim {} "
      "--action-dim {} --iters {} --rounds {} --threads {} --seed {}{}{}",
      environment, o.python, o.eager_script, o.ensemble, o.hidden, o.layers, o.actor_hidden, o.batch, o.state_dim,
      o.action_dim, o.iters, o.rounds, thread_count(), o.seed, o.phases ? " --phases" : "", bf16 ? " --bf16" : "");
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) throw std::runtime_error(fmt::format("bench update --compare-eager: cannot run {}", o.python));
  std::string output;
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
  const int status = pclose(pipe);
  if (status != 0)
    throw std::runtime_error(fmt::format(
        "bench update --compare-eager: `{} {}` failed (status {}): it needs Debian's python3-torch (--python) and "
        "the script (--eager-script, run from the repository root)", o.python, o.eager_script, status));
  try {
    nlohmann::json report = nlohmann::json::parse(output);
    report.at("updates_per_s").get<double>();
    report.at("best_updates_per_s").get<double>();
    return report;
  } catch (const nlohmann::json::exception&) {
    throw std::runtime_error(fmt::format("bench update --compare-eager: {} printed no updates_per_s: '{}'",
                                         o.eager_script, output.substr(0, 200)));
  }
}

nlohmann::json measure_case(const BenchOptions& o, const std::string& name, double sgemm, double bf16_gemm) {
  torch::manual_seed(o.seed);
  at::Generator generator = at::detail::createCPUGenerator(o.seed + 1);
  GaussianActorOptions actor_options;
  actor_options.state_dim = o.state_dim;
  actor_options.action_dim = o.action_dim;
  actor_options.hidden_sizes = {o.actor_hidden, o.actor_hidden};
  GaussianActor actor(actor_options);
  const std::vector<Batch> batches = make_batches(o, 8);

  // One CriticTrainer per dtype, float32 first (its numbers are the stacked_* keys), all from the
  // same initial weights.
  std::vector<std::unique_ptr<StackedUpdate>> by_dtype;
  for (const auto& dtype : o.dtypes) {
    torch::manual_seed(o.seed);
    by_dtype.push_back(std::make_unique<StackedUpdate>(o, bench::parse_compute_dtype("update", dtype)));
  }
  AutogradUpdate autograd(o);
  LoopUpdate loop(o);
  std::vector<std::function<void(int)>> variants{
      [&](int i) { autograd.step(batches[i % batches.size()], actor, generator); },
      [&](int i) { loop.step(batches[i % batches.size()], actor, generator); }};
  for (auto& update : by_dtype)
    variants.push_back([&, u = update.get()](int i) { u->step(batches[i % batches.size()], actor, generator); });
  auto timings = time_in_turns(variants, o.iters, o.rounds);
  timings.insert(timings.begin(), timings[2]);  // timings[0]: the first dtype's CriticTrainer, as before
  // Rates from the median update (robust to a shared machine); best = the fastest single update.
  const double stacked_rate = 1.0 / median(timings[0]), autograd_rate = 1.0 / median(timings[1]);
  const double loop_rate = 1.0 / median(timings[2]);
  const double stacked_best = 1.0 / minimum(timings[0]), autograd_best = 1.0 / minimum(timings[1]);
  const double loop_best = 1.0 / minimum(timings[2]);

  // Analytic FLOPs per update: online forward over E members, backward ~2x forward, target forward
  // over the 2 drawn members, the actor's forward for a'. Norms, activations and Adam not counted.
  const double critic_row = member_flops_per_row(o.state_dim + o.action_dim, o.hidden, o.layers, 1);
  const double actor_row = member_flops_per_row(o.state_dim, o.actor_hidden, 2, 2 * o.action_dim);
  const double flops_per_update = o.batch * (3.0 * o.ensemble * critic_row + 2.0 * critic_row + actor_row);
  const double gflops = flops_per_update * stacked_rate / 1e9;
  nlohmann::json result{{"name", name},
                        {"stacked_updates_per_s", stacked_rate},
                        {"autograd_updates_per_s", autograd_rate},
                        {"loop_updates_per_s", loop_rate},
                        {"stacked_best_updates_per_s", stacked_best},
                        {"autograd_best_updates_per_s", autograd_best},
                        {"loop_best_updates_per_s", loop_best},
                        {"best_speedup", stacked_best / loop_best},
                        {"best_gflops", flops_per_update * stacked_best / 1e9},
                        {"speedup", stacked_rate / loop_rate},
                        {"speedup_vs_autograd", stacked_rate / autograd_rate},
                        {"gflops", gflops},
                        {"gflops_fraction_of_sgemm", gflops / sgemm},
                        {"flops_per_update", flops_per_update},
                        {"ensemble", o.ensemble},
                        {"hidden", std::vector<int64_t>(o.layers, o.hidden)},
                        {"actor_hidden", o.actor_hidden},
                        {"batch", o.batch},
                        {"state_dim", o.state_dim},
                        {"action_dim", o.action_dim}};
  const auto phases_of = [&](StackedUpdate& update) {
    std::array<std::vector<double>, 3> ms;
    for (int i = 0; i < o.iters * o.rounds; ++i) {
      const auto phase = update.timed_step(batches[i % batches.size()], actor, generator);
      for (size_t k = 0; k < ms.size(); ++k) ms[k].push_back(phase[k]);
    }
    return nlohmann::json{{"target", median(ms[0])}, {"gradients", median(ms[1])}, {"adam_polyak", median(ms[2])}};
  };
  // The dtype column: every CriticTrainer dtype of the same run, against the first (float32).
  nlohmann::json dtypes = nlohmann::json::array();
  for (size_t d = 0; d < by_dtype.size(); ++d) {
    const std::vector<double>& t = timings[3 + d];
    const double rate = 1.0 / median(t);
    nlohmann::json row{{"dtype", o.dtypes[d]},
                       {"updates_per_s", rate},
                       {"best_updates_per_s", 1.0 / minimum(t)},
                       {"speedup_vs_first", rate / stacked_rate},
                       {"gflops", flops_per_update * rate / 1e9},
                       {"gflops_fraction_of_sgemm", flops_per_update * rate / 1e9 / sgemm},
                       {"gflops_fraction_of_bf16_gemm", flops_per_update * rate / 1e9 / bf16_gemm}};
    if (o.phases) row["phases_ms"] = phases_of(*by_dtype[d]);
    dtypes.push_back(row);
  }
  if (o.phases) result["phases_ms"] = dtypes.front()["phases_ms"];
  if (o.compare_eager) {
    const nlohmann::json eager = eager_report(o, false, false), tuned = eager_report(o, true, false);
    const nlohmann::json tuned_bf16 = eager_report(o, true, true);  // torch.autocast("cpu", bfloat16)
    const double tuned_bf16_rate = tuned_bf16["updates_per_s"];
    result["eager_bf16_tuned_updates_per_s"] = tuned_bf16_rate;
    result["eager_bf16_tuned_best_updates_per_s"] = tuned_bf16["best_updates_per_s"];
    const double best_eager = std::max(tuned["updates_per_s"].get<double>(), tuned_bf16_rate);
    result["best_eager_tuned_updates_per_s"] = best_eager;
    for (auto& row : dtypes) row["speedup_vs_best_eager_tuned"] = row["updates_per_s"].get<double>() / best_eager;
    const double eager_rate = eager["updates_per_s"], tuned_rate = tuned["updates_per_s"];
    const double eager_best = eager["best_updates_per_s"], tuned_best = tuned["best_updates_per_s"];
    result["eager_updates_per_s"] = eager_rate;
    result["eager_tuned_updates_per_s"] = tuned_rate;
    result["eager_best_updates_per_s"] = eager_best;
    result["eager_tuned_best_updates_per_s"] = tuned_best;
    result["speedup_vs_eager"] = stacked_rate / eager_rate;
    result["speedup_vs_eager_tuned"] = stacked_rate / tuned_rate;
    result["best_speedup_vs_eager"] = stacked_best / eager_best;
    result["best_speedup_vs_eager_tuned"] = stacked_best / tuned_best;
    if (o.phases) {
      nlohmann::json phases;
      for (const char* name : {"target_ms", "forward_ms", "backward_ms", "adam_ms", "polyak_ms"})
        phases[name] = tuned.value(name, 0.0);
      result["eager_tuned_phases_ms"] = phases;
      nlohmann::json bf16_phases;
      for (const char* name : {"target_ms", "forward_ms", "backward_ms", "adam_ms", "polyak_ms"})
        bf16_phases[name] = tuned_bf16.value(name, 0.0);
      result["eager_bf16_tuned_phases_ms"] = bf16_phases;
    }
  }
  result["dtypes"] = dtypes;
  return result;
}

void run_benchmark(const BenchOptions& o) {
  if (o.iters < 1 || o.rounds < 1 || o.batch < 1 || o.state_dim < 1 || o.action_dim < 1 ||
      o.hidden < 1 || o.layers < 1 || o.actor_hidden < 1 || o.sgemm_size < 1)
    throw std::invalid_argument("bench update: every size and count must be >= 1");
  if (o.ensemble < 2)
    throw std::invalid_argument("bench update: --ensemble must be >= 2 (the target takes the min of 2)");
  std::vector<BenchOptions> sizes;
  for (const auto& name : o.cases) sizes.push_back(case_sizes(o, name));  // every name checked before timing
  bench::parse_compute_dtypes("update", o.dtypes);
  const double sgemm = sgemm_gflops(o.sgemm_size, o.rounds + 1);
  const double bf16_gemm = bf16_bmm_gflops(o.rounds + 1);
  nlohmann::json cases = nlohmann::json::array();
  for (size_t i = 0; i < sizes.size(); ++i) cases.push_back(measure_case(sizes[i], o.cases[i], sgemm, bf16_gemm));

  if (o.json) {
    const nlohmann::json report{{"benchmark", "update"},
                                {"cases", cases},
                                {"sgemm_gflops", sgemm},
                                {"bf16_gemm_gflops", bf16_gemm},
                                {"blas", loaded_blas_library()},
                                {"threads", thread_count()},
                                {"iters", o.iters},
                                {"rounds", o.rounds},
                                {"sgemm_size", o.sgemm_size},
                                {"keep_freed_memory", keeps_freed_memory()}};
    std::cout << report.dump() << std::endl;
    return;
  }
  std::cout << fmt::format(
      "critic-ensemble TD update, batch {} state {} action {} ({} updates per variant, in turns of {}; median update, "
      "best in brackets); sgemm {}^3: {:.1f} GFLOP/s; bf16 bmm 10 x 256^3: {:.1f} GFLOP/s\n",
      o.batch, o.state_dim, o.action_dim, o.iters * o.rounds, o.iters, o.sgemm_size, sgemm, bf16_gemm);
  for (const auto& c : cases) {
    std::cout << fmt::format("{}: E={} hidden={} actor {}\n", c["name"].get<std::string>(), c["ensemble"].get<int64_t>(),
                             fmt::join(c["hidden"].get<std::vector<int64_t>>(), "x"), c["actor_hidden"].get<int64_t>());
    std::cout << fmt::format("  stacked, CriticTrainer     : {:8.1f} updates/s  ({:.1f})\n",
                             c["stacked_updates_per_s"].get<double>(), c["stacked_best_updates_per_s"].get<double>());
    std::cout << fmt::format("  stacked, autograd + Adam   : {:8.1f} updates/s  ({:.1f}), CriticTrainer {:.2f}x\n",
                             c["autograd_updates_per_s"].get<double>(), c["autograd_best_updates_per_s"].get<double>(),
                             c["speedup_vs_autograd"].get<double>());
    std::cout << fmt::format("  loop of MLP modules        : {:8.1f} updates/s  ({:.1f}), stacked {:.2f}x\n",
                             c["loop_updates_per_s"].get<double>(), c["loop_best_updates_per_s"].get<double>(),
                             c["speedup"].get<double>());
    std::cout << fmt::format("  stacked GFLOP/s            : {:8.1f}  ({:.2f} of sgemm, {:.3f} GFLOP per update)\n",
                             c["gflops"].get<double>(), c["gflops_fraction_of_sgemm"].get<double>(),
                             c["flops_per_update"].get<double>() / 1e9);
    for (const auto& d : c["dtypes"]) {
      std::cout << fmt::format("  CriticTrainer, {:<9}   : {:8.1f} updates/s  ({:.1f}), {:.2f}x the first, {:.1f} GFLOP/s "
                               "({:.2f} of bf16 bmm)",
                               d["dtype"].get<std::string>(), d["updates_per_s"].get<double>(),
                               d["best_updates_per_s"].get<double>(), d["speedup_vs_first"].get<double>(),
                               d["gflops"].get<double>(), d["gflops_fraction_of_bf16_gemm"].get<double>());
      if (d.contains("speedup_vs_best_eager_tuned"))
        std::cout << fmt::format(", {:.2f}x the best tuned eager", d["speedup_vs_best_eager_tuned"].get<double>());
      std::cout << "\n";
      if (d.contains("phases_ms"))
        std::cout << fmt::format("    phases (ms)             : target {:.3f}, gradients {:.3f}, Adam + Polyak {:.3f}\n",
                                 d["phases_ms"]["target"].get<double>(), d["phases_ms"]["gradients"].get<double>(),
                                 d["phases_ms"]["adam_polyak"].get<double>());
    }
    if (c.contains("eager_updates_per_s"))
      std::cout << fmt::format(
          "  eager PyTorch              : {:8.1f} updates/s as installed ({:.2f}x), {:.1f} allocator tuned ({:.2f}x); "
          "best {:.1f} ({:.2f}x) and {:.1f} ({:.2f}x)\n",
          c["eager_updates_per_s"].get<double>(), c["speedup_vs_eager"].get<double>(),
          c["eager_tuned_updates_per_s"].get<double>(), c["speedup_vs_eager_tuned"].get<double>(),
          c["eager_best_updates_per_s"].get<double>(), c["best_speedup_vs_eager"].get<double>(),
          c["eager_tuned_best_updates_per_s"].get<double>(), c["best_speedup_vs_eager_tuned"].get<double>());
    if (c.contains("eager_bf16_tuned_updates_per_s"))
      std::cout << fmt::format("  eager PyTorch, autocast bf16: {:6.1f} updates/s allocator tuned (best {:.1f})\n",
                               c["eager_bf16_tuned_updates_per_s"].get<double>(),
                               c["eager_bf16_tuned_best_updates_per_s"].get<double>());
    if (c.contains("eager_tuned_phases_ms")) {
      const auto& p = c["eager_tuned_phases_ms"];
      std::cout << fmt::format("  eager tuned phases (ms)    : target {:.3f}, forward {:.3f}, backward {:.3f}, Adam {:.3f}, "
                               "Polyak {:.3f}\n", p["target_ms"].get<double>(), p["forward_ms"].get<double>(),
                               p["backward_ms"].get<double>(), p["adam_ms"].get<double>(), p["polyak_ms"].get<double>());
    }
  }
  std::cout << fmt::format("BLAS: {}\nthreads: {}\nkeep freed memory: {}\n", loaded_blas_library(), thread_count(),
                           keeps_freed_memory() ? "yes" : "no (--default-malloc)");
}

const qwm::cli::Command bench_update_command(
    "bench update", "time one critic-ensemble TD update: CriticTrainer vs autograd vs a loop of MLPs",
    [](CLI::App& cmd) {
      auto options = std::make_shared<BenchOptions>();
      cmd.add_flag("--json", options->json, "print one JSON object instead of the table");
      cmd.add_option("--iters", options->iters, "timed updates per variant and round")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--rounds", options->rounds, "rounds (total updates per variant = iters x rounds)")
          ->check(CLI::Range(1, 1000));
      cmd.add_option("--state-dim", options->state_dim, "state dimension (19 = lift)")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--action-dim", options->action_dim, "action dimension")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--batch", options->batch, "batch size")->check(CLI::Range(1, 1000000));
      cmd.add_option("--ensemble", options->ensemble, "critics in the ensemble")
          ->check(CLI::Range(2, 1000));
      cmd.add_option("--hidden", options->hidden, "hidden width")->check(CLI::Range(1, 100000));
      cmd.add_option("--layers", options->layers, "hidden layers")->check(CLI::Range(1, 100));
      cmd.add_option("--sgemm-size", options->sgemm_size, "n of the n x n x n sgemm reference")
          ->check(CLI::Range(1, 16384));
      cmd.add_option("--actor-hidden", options->actor_hidden, "hidden width of the actor (2 layers) for a'")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--seed", options->seed, "seed of the weights and batches");
      cmd.add_option("--cases", options->cases,
                     "sizes to time: paper (10 x 256x3, actor 256), cpu (5 x 128x2, actor 128), custom (the size flags)")
          ->delimiter(',')
          ->capture_default_str();
      bench::add_dtypes_option(cmd, options->dtypes,
                               "CriticTrainer compute dtypes timed in turns; the first is the stacked_* numbers");
      cmd.add_flag("--compare-eager", options->compare_eager,
                   "also time tools/bench_update_eager.py (eager PyTorch) as installed and with the allocator tuned, "
                   "and with the allocator tuned under torch.autocast(\"cpu\", bfloat16)");
      cmd.add_flag("--phases", options->phases,
                   "also time the phases of the CriticTrainer update (target, gradients, Adam + Polyak), and with "
                   "--compare-eager those of the tuned eager update");
      cmd.add_option("--python", options->python, "the Python with torch for --compare-eager")->capture_default_str();
      cmd.add_option("--eager-script", options->eager_script, "the eager script for --compare-eager")
          ->capture_default_str();
      cmd.callback([options] { run_benchmark(*options); });
    });

}  // namespace
}  // namespace qwm::models
#endif  // QWM_BUILD_BENCH
