// qwm bench search: the batched tree-search kernel against the one-node-at-a-time reference on
// the paper's network sizes with random weights (docs/performance.md, "Tree search"), and the
// search over pixel states at the pixel cpu profile's sizes (cases named pixel-*).
#ifdef QWM_BUILD_BENCH
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <tuple>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "qwm/runtime.h"
#include "search/adapters.h"
#include "search/gumbel_search.h"
#include "search/mppi.h"
#include "search/pixel_adapters.h"
#include "search/reference_search.h"
#include "search/tree_planner.h"
#include "search/tree_search.h"
#include "tools/bench_dtypes.h"
#include "tools/command_registry.h"

namespace qwm::search {
namespace {

// Paper sizes for lift: state 19, action 7.
constexpr int64_t kStateDim = 19;
constexpr int64_t kActionDim = 7;

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Seconds per call of `fn`: a first (warm-up) call, which is the measurement when it alone takes
// `min_seconds` (slow cases stay affordable); else at least `min_reps` more calls and
// `min_seconds`.
double time_per_call(const std::function<void()>& fn, int min_reps, double min_seconds) {
  const auto first = std::chrono::steady_clock::now();
  fn();
  const double first_seconds = seconds_since(first);
  if (first_seconds >= min_seconds) return first_seconds;
  int reps = 0;
  const auto start = std::chrono::steady_clock::now();
  while (reps < min_reps || seconds_since(start) < min_seconds) {
    fn();
    ++reps;
  }
  return seconds_since(start) / reps;
}

// 2 * (weight-matrix entries) of a module: the multiply-add FLOPs of one input row through every
// matrix it holds (biases, norms and activations are not counted).
double matrix_flops(const torch::nn::Module& module, const std::string& prefix = "") {
  double total = 0.0;
  for (const auto& p : module.named_parameters()) {
    if (p.value().dim() >= 2 && p.key().rfind(prefix, 0) == 0) total += 2.0 * p.value().numel();
  }
  return total;
}

// Counting wrappers: calls and FLOPs (rows times a per-row cost) of every network call.
struct Counter {
  int64_t calls = 0;
  double flops = 0.0;
  void reset() { calls = 0, flops = 0.0; }
};

struct CountingSampler : ActionSampler {
  ActionSampler* inner;
  Counter* counter;
  double flops_per_state, flops_per_candidate;
  CountingSampler(ActionSampler* i, Counter* c, double per_state, double per_candidate)
      : inner(i), counter(c), flops_per_state(per_state), flops_per_candidate(per_candidate) {}
  torch::Tensor sample(const State& s, int64_t n, at::Generator& g) override {
    ++counter->calls;
    counter->flops += s.batch_size() * (flops_per_state + n * flops_per_candidate);
    return inner->sample(s, n, g);
  }
};

struct CountingWorldModel : WorldModel {
  WorldModel* inner;
  Counter* counter;
  double flops_per_row;
  CountingWorldModel(WorldModel* i, Counter* c, double f) : inner(i), counter(c), flops_per_row(f) {}
  State step(const State& s, const torch::Tensor& a, int64_t k, at::Generator& g) override {
    ++counter->calls;
    // A deterministic DynamicsModel runs its network once per row whatever k is.
    counter->flops += s.batch_size() * flops_per_row * (inner->is_deterministic() ? 1 : k);
    return inner->step(s, a, k, g);
  }
  bool is_deterministic() const override { return inner->is_deterministic(); }
};

struct CountingCritic : Critic {
  Critic* inner;
  Counter* counter;
  double flops_per_row;
  CountingCritic(Critic* i, Counter* c, double f) : inner(i), counter(c), flops_per_row(f) {}
  torch::Tensor q(const State& s, const torch::Tensor& a) override {
    ++counter->calls;
    counter->flops += s.batch_size() * flops_per_row;
    return inner->q(s, a);
  }
};

struct Networks {
  models::CriticEnsemble critic{nullptr};
  models::GaussianActor actor{nullptr};
  models::FlowPolicy flow{nullptr};
  models::EditPolicy edit{nullptr};
  models::DynamicsModel dynamics{nullptr};

  Networks() {
    models::CriticEnsembleOptions c;
    c.state_dim = kStateDim, c.action_dim = kActionDim;  // 10 x (256, 256, 256), LayerNorm
    critic = models::CriticEnsemble(c);
    models::GaussianActorOptions g;
    g.state_dim = kStateDim, g.action_dim = kActionDim;  // (256, 256)
    actor = models::GaussianActor(g);
    models::FlowPolicyOptions f;
    f.state_dim = kStateDim, f.action_dim = kActionDim;  // 3 residual blocks of 256, 10 steps
    flow = models::FlowPolicy(f);
    models::EditPolicyOptions e;
    e.state_dim = kStateDim, e.action_dim = kActionDim;
    edit = models::EditPolicy(e);
    models::DynamicsModelOptions d;
    d.state_dim = kStateDim, d.action_dim = kActionDim;  // deterministic residual 3 x 256
    dynamics = models::DynamicsModel(d);
    for (torch::nn::Module* m : std::vector<torch::nn::Module*>{
             critic.get(), actor.get(), flow.get(), edit.get(), dynamics.get()}) {
      m->eval();
      models::set_requires_grad(*m, false);
    }
  }
  // compute.dtype as an agent and its QwmPolicy set it: the critic's and the world model's matrix
  // multiplies (the actor, flow and edit policies stay float32).
  void set_compute_dtype(c10::ScalarType dtype) {
    critic->network()->set_compute_dtype(dtype);
    dynamics->set_compute_dtype(dtype);
  }
};

// The pixel search at the pixel cpu profile's sizes (configs/profiles/pixel-cpu.yaml): 64 px, two
// cameras, the DrQ-v2 encoder of 16 channels, 5 critics of 128 x 2 and EXPO of width 128 on its
// features, and the video world model (autoencoders of width 32, U-Net of width 32).
constexpr int64_t kPixelSize = 64, kProprio = 15, kTokens = 16;

struct PixelNetworks {
  models::MultiCameraEncoder encoder{nullptr};
  models::CriticEnsemble critic{nullptr};
  models::FlowPolicy flow{nullptr};
  models::EditPolicy edit{nullptr};
  models::VideoWorldModel world_model{nullptr};

  PixelNetworks() {
    models::MultiCameraEncoderOptions e;
    e.encoder.image_size = kPixelSize;
    e.encoder.conv_channels = 16;
    e.proprio_dim = kProprio;
    e.vocab_size = 20;
    encoder = models::MultiCameraEncoder(e);
    const int64_t features = e.feature_dim();
    models::CriticEnsembleOptions c;
    c.state_dim = features, c.action_dim = kActionDim, c.ensemble_size = 5, c.hidden_sizes = {128, 128};
    critic = models::CriticEnsemble(c);
    models::FlowPolicyOptions f;
    f.state_dim = features, f.action_dim = kActionDim, f.width = 128, f.blocks = 2, f.sampling_steps = 5;
    f.time_embedding_dim = 64;
    flow = models::FlowPolicy(f);
    models::EditPolicyOptions d;
    d.state_dim = features, d.action_dim = kActionDim, d.hidden_sizes = {128, 128};
    edit = models::EditPolicy(d);
    models::VideoWorldModelOptions w;
    w.autoencoder.image_size = kPixelSize;
    w.proprio_dim = kProprio, w.action_dim = kActionDim, w.vocab_size = 20, w.width = 32;
    world_model = models::VideoWorldModel(w);
    for (torch::nn::Module* m : std::vector<torch::nn::Module*>{encoder.get(), critic.get(), flow.get(), edit.get(),
                                                                 world_model.get()}) {
      m->eval();
      models::set_requires_grad(*m, false);
    }
  }
  // compute.dtype as a pixel agent and the pixel search set it (channels-last, the default, kept).
  void set_compute_dtype(c10::ScalarType dtype) {
    models::ConvCompute compute = encoder->compute();
    compute.dtype = dtype;
    encoder->set_compute(compute);
    world_model->set_compute(compute);
    critic->network()->set_compute_dtype(dtype);
  }
};

// Multiply-add FLOPs x 2 of a k x k conv from `in` to `out` channels over a res x res output.
double conv_flops(int64_t in, int64_t out, int64_t k, int64_t res) { return 2.0 * in * out * k * k * res * res; }

// One observation through the encoder: every camera's conv stack and Linear.
double encoder_flops(const models::MultiCameraEncoderOptions& o) {
  const auto& e = o.encoder;
  int64_t side = (e.image_size - 3) / 2 + 1;
  double flops = conv_flops(e.input_channels(), e.conv_channels, 3, side);
  for (int64_t layer = 1; layer < e.conv_layers; ++layer) flops += conv_flops(e.conv_channels, e.conv_channels, 3, side -= 2);
  flops += 2.0 * e.flat_dim() * e.feature_dim;
  return static_cast<double>(o.cameras.size()) * flops;
}

// One next-state sample of the video world model: sampling_steps U-Net passes (convs counted per
// output position, its Linear layers once), then every camera's decoder.
double world_model_flops(models::VideoWorldModel& model) {
  const auto& o = model->options();
  const int64_t c = o.latent_channels(), w = o.width, h = o.latent_size();
  auto block = [](int64_t in, int64_t out, int64_t res) {
    return conv_flops(in, out, 3, res) + conv_flops(out, out, 3, res) + conv_flops(in, out, 1, res);
  };
  double linears = 0.0;
  for (const auto& p : model->named_parameters())
    if (p.value().dim() == 2 && p.key().rfind("autoencoder_", 0) != 0 && p.key() != "instruction.weight")
      linears += 2.0 * p.value().numel();
  const double unet = conv_flops(2 * c, w, 3, h) + block(w, w, h) + conv_flops(w, 2 * w, 3, h / 2) +
                      2 * block(2 * w, 2 * w, h / 2) + conv_flops(2 * w, w, 3, h) + block(2 * w, w, h) +
                      conv_flops(w, c, 3, h);
  const auto& a = o.autoencoder;
  double decoder = conv_flops(a.latent_channels, a.width, 3, h);
  for (int64_t i = 0, res = h * 2; i < a.downsamples; ++i, res *= 2)
    decoder += i + 1 == a.downsamples ? conv_flops(a.width, 3, 3, res) : 2 * conv_flops(a.width, a.width, 3, res);
  return o.sampling_steps * (unet + linears) + o.streams() * decoder;
}

models::PixelObservation random_pixel_observation(int64_t batch) {
  models::PixelObservation obs;
  for (int camera = 0; camera < 2; ++camera)
    obs.images.push_back(torch::randint(0, 256, {batch, kPixelSize, kPixelSize, 3}, torch::TensorOptions().dtype(torch::kUInt8)));
  obs.proprio = torch::randn({batch, kProprio});
  obs.tokens = torch::randint(1, 20, {batch, kTokens}, torch::kLong);
  return obs;
}

struct Case {
  std::string name;
  std::string sampler;  // "gaussian", "expo", or "pixel-expo" (the pixel search)
  int64_t batch;
  SearchParams params;  // the tree's, and for MPPI the tree its samples = 0 is matched to
  PlannerKind planner = PlannerKind::Tree;
  MppiParams mppi = {};
  GumbelParams gumbel = {};
};

// Measured sgemm throughput on a matrix the size of a critic hidden layer at B = 16 scale.
double sgemm_gflops(double min_seconds) {
  c10::InferenceMode guard;
  const int64_t m = 4096, k = 256, n = 256;
  const auto a = torch::randn({m, k}), b = torch::randn({k, n});
  auto c = torch::empty({m, n});
  const double seconds =
      time_per_call([&] { torch::mm_out(c, a, b); }, 20, min_seconds);
  return 2.0 * m * k * n / seconds / 1e9;
}

// Where the critic's time goes at the paper's B = 1 layer size (512 rows): the whole ensemble
// against its matrix multiplies and its LayerNorm on [E, B, W] and on the same data as 2-D.
nlohmann::json critic_diagnostics(Networks& nets, double min_seconds) {
  c10::InferenceMode guard;
  const int64_t rows = 512, members = 10, width = 256;
  const auto s = torch::randn({rows, kStateDim}), a = torch::randn({rows, kActionDim});
  const auto h = torch::randn({members, rows, width}), w = torch::randn({members, width, width});
  const auto b = torch::randn({members, 1, width});
  const auto flat = h.view({members * rows, width});
  nlohmann::json out{
      {"rows", rows},
      {"critic_mean_s", time_per_call([&] { nets.critic->mean(s, a); }, 3, min_seconds)},
      {"baddbmm_256_s", time_per_call([&] { torch::baddbmm(b, h, w); }, 3, min_seconds)},
      {"layer_norm_3d_s", time_per_call([&] { torch::layer_norm(h, {width}); }, 3, min_seconds)},
      {"layer_norm_2d_s", time_per_call([&] { torch::layer_norm(flat, {width}); }, 3, min_seconds)}};
  return out;
}

void run_benchmark(bool json_output, int reference_decisions, double min_seconds, uint64_t seed,
                   bool quick, bool diagnostics_only, const std::vector<std::string>& dtype_names) {
  const std::vector<c10::ScalarType> dtypes = bench::parse_compute_dtypes("search", dtype_names);
  torch::manual_seed(seed);
  Networks nets;
  if (diagnostics_only) {
    const auto d = critic_diagnostics(nets, min_seconds);
    if (json_output) {
      std::cout << d.dump(2) << "\n";
    } else {
      fmt::print("512 rows: CriticEnsemble::mean {:.4f} s; one [10,512,256]x[10,256,256] baddbmm "
                 "{:.4f} s; layer_norm [10,512,256] {:.4f} s, same data as [5120,256] {:.4f} s\n",
                 d["critic_mean_s"].get<double>(), d["baddbmm_256_s"].get<double>(),
                 d["layer_norm_3d_s"].get<double>(), d["layer_norm_2d_s"].get<double>());
    }
    return;
  }
  Counter counter;
  EnsembleCritic critic(nets.critic);
  GaussianActorSampler gaussian(nets.actor);
  ExpoSampler expo(nets.flow, nets.edit, ExpoProposal::Edited);
  DynamicsWorldModel world(nets.dynamics);

  const double critic_flops = matrix_flops(*nets.critic);
  const auto flow_options = nets.flow->options();
  const double flow_step_flops = matrix_flops(*nets.flow, "block") +
                                 matrix_flops(*nets.flow, "output") +
                                 2.0 * flow_options.width * kActionDim;
  const double expo_per_candidate =
      flow_options.sampling_steps * flow_step_flops + matrix_flops(*nets.edit);
  const double expo_per_state = 2.0 * flow_options.width * kStateDim;
  CountingCritic counting_critic(&critic, &counter, critic_flops);
  CountingSampler counting_gaussian(&gaussian, &counter, matrix_flops(*nets.actor), 0.0);
  CountingSampler counting_expo(&expo, &counter, expo_per_state, expo_per_candidate);
  CountingWorldModel counting_world(&world, &counter, matrix_flops(*nets.dynamics));

  std::vector<Case> cases;
  const SearchParams paper;  // N=8, K=8, D=4, J=1, N_leaf=8, lambda=0.1
  for (const std::string sampler : {"gaussian", "expo"}) {
    for (int64_t batch : {1, 16}) {
      cases.push_back({sampler + "-paper-B" + std::to_string(batch), sampler, batch, paper});
    }
    if (quick) continue;
    auto d2 = paper;
    d2.depth = 2;
    cases.push_back({sampler + "-D2-B1", sampler, 1, d2});
    auto j4 = paper;
    j4.beam = 4;
    cases.push_back({sampler + "-J4-B1", sampler, 1, j4});
  }
  auto no_collapse = paper;
  no_collapse.collapse_deterministic = false;
  cases.push_back({"gaussian-paper-B16-no-collapse", "gaussian", 16, no_collapse});
  // MPPI on the same networks: its samples matched to the paper tree's network rows, and
  // TD-MPC2's own 512 samples (about 3.5 x the rows).
  MppiParams matched;
  matched.samples = 0;
  for (int64_t batch : {1, 16}) {
    cases.push_back({"mppi-gaussian-paper-B" + std::to_string(batch), "gaussian", batch, paper, PlannerKind::Mppi, matched});
    if (!quick) cases.push_back({"mppi-expo-paper-B" + std::to_string(batch), "expo", batch, paper, PlannerKind::Mppi, matched});
  }
  if (!quick) cases.push_back({"mppi-gaussian-tdmpc2-B1", "gaussian", 1, paper, PlannerKind::Mppi, MppiParams{}});
  // EfficientZero V2's sampled Gumbel search at its defaults (16 arms, 32 simulations) on the same networks.
  for (int64_t batch : {1, 16})
    cases.push_back({"gumbel-gaussian-ezv2-B" + std::to_string(batch), "gaussian", batch, paper, PlannerKind::Gumbel});

  PixelNetworks pixel_nets;
  const PixelStateLayout layout{2};
  EnsembleCritic pixel_feature_critic(pixel_nets.critic);
  ExpoSampler pixel_expo(pixel_nets.flow, pixel_nets.edit, ExpoProposal::Edited);
  PixelFeatureSampler pixel_sampler(pixel_nets.encoder, &pixel_expo, layout);
  PixelFeatureCritic pixel_critic(pixel_nets.encoder, &pixel_feature_critic, layout);
  VideoWorldModelAdapter pixel_world(pixel_nets.world_model);
  const double pixel_encoder_flops = encoder_flops(pixel_nets.encoder->options());
  const auto& pixel_flow = pixel_nets.flow->options();
  const double pixel_flow_step = matrix_flops(*pixel_nets.flow, "block") + matrix_flops(*pixel_nets.flow, "output") +
                                 2.0 * pixel_flow.width * kActionDim;
  CountingSampler counting_pixel_sampler(&pixel_sampler, &counter,
                                         pixel_encoder_flops + 2.0 * pixel_flow.width * pixel_flow.state_dim,
                                         pixel_flow.sampling_steps * pixel_flow_step + matrix_flops(*pixel_nets.edit));
  CountingCritic counting_pixel_critic(&pixel_critic, &counter, pixel_encoder_flops + matrix_flops(*pixel_nets.critic));
  CountingWorldModel counting_pixel_world(&pixel_world, &counter, world_model_flops(pixel_nets.world_model));
  SearchParams pixel_cpu;  // configs/profiles/pixel-cpu.yaml
  pixel_cpu.n = 4, pixel_cpu.k = 2, pixel_cpu.depth = 2, pixel_cpu.beam = 1, pixel_cpu.n_leaf = 4;
  cases.push_back({"pixel-expo-cpu-B1", "pixel-expo", 1, pixel_cpu});
  if (!quick) {
    cases.push_back({"pixel-expo-cpu-B4", "pixel-expo", 4, pixel_cpu});
    cases.push_back({"pixel-expo-paper-B1", "pixel-expo", 1, paper});
  }

  const double sgemm = sgemm_gflops(min_seconds / 2);
  auto generator = at::detail::createCPUGenerator(seed);
  // Rate and network calls per decision; the reference's do not depend on B (one env at a time).
  std::map<std::string, std::pair<double, double>> reference_cache;
  nlohmann::json results = nlohmann::json::array();
  std::map<std::string, double> batched_rate;  // of the first dtype
  // One case under the compute dtype the networks are set to: its JSON item (printed as a row).
  auto measure = [&](const Case& c, const std::string& dtype) -> nlohmann::json {
    const std::string label = dtypes.size() > 1 ? c.name + " " + dtype : c.name;
    const bool pixel = c.sampler == "pixel-expo";
    ActionSampler* sampler = pixel ? static_cast<ActionSampler*>(&counting_pixel_sampler)
                             : c.sampler == "gaussian" ? static_cast<ActionSampler*>(&counting_gaussian)
                                                       : &counting_expo;
    const SearchModels models =
        pixel ? SearchModels{sampler, &counting_pixel_world, &counting_pixel_critic, nullptr}
              : SearchModels{sampler, &counting_world, &counting_critic, nullptr};
    auto make_roots = [&](int64_t batch) {
      c10::InferenceMode guard;
      return pixel ? make_pixel_root(pixel_nets.world_model, random_pixel_observation(batch))
                   : State(torch::randn({batch, kStateDim}));
    };
    std::unique_ptr<Planner> planner;
    auto mppi = c.mppi;
    if (c.planner == PlannerKind::Gumbel) {
      planner = std::make_unique<GumbelPlanner>(c.gumbel, models);
    } else if (c.planner == PlannerKind::Mppi) {
      if (mppi.samples == 0) mppi.samples = matched_samples(mppi, network_rows(c.params, world.is_deterministic()));
      planner = std::make_unique<MppiPlanner>(mppi, models, kActionDim);
    } else {
      planner = std::make_unique<TreePlanner>(c.params, models);
    }
    const State roots = make_roots(c.batch);
    counter.reset();
    planner->plan(roots, generator, {});
    const int64_t calls = counter.calls;
    const double flops = counter.flops;
    const double batched_seconds =
        time_per_call([&] { planner->plan(roots, generator, {}); }, 3, min_seconds);
    const double batched_per_s = c.batch / batched_seconds;
    const double gflops = flops * (1.0 / batched_seconds) / 1e9;
    const bool mppi_case = c.planner == PlannerKind::Mppi;
    // What every case reports beside its own settings.
    const nlohmann::json timing{{"dtype", dtype}, {"batched_per_s", batched_per_s}, {"network_calls_per_search", calls},
                                {"gflop_per_decision", flops / c.batch / 1e9}, {"gflops", gflops},
                                {"sgemm_gflops", sgemm},              {"gflops_over_sgemm", gflops / sgemm}};
    auto with_timing = [&](nlohmann::json item) {
      item.update(timing);
      return item;
    };
    if (c.planner == PlannerKind::Gumbel) {  // no one-node-at-a-time reference either
      const nlohmann::json item = with_timing({{"name", c.name},
                                     {"planner", "gumbel"},
                                     {"sampler", c.sampler},
                                     {"b", c.batch},
                                     {"root_samples", c.gumbel.root_samples},
                                     {"simulations", c.gumbel.simulations},
                                     {"inner_samples", c.gumbel.inner_samples}});
      if (!json_output) {
        fmt::print("{:<32} batched {:9.2f}/s  {} arms, {} simulations  calls/search {:4d}  GFLOP/decision {:6.3f}  "
                   "GFLOP/s {:6.1f} ({:.2f} of sgemm)\n",
                   label, batched_per_s, c.gumbel.root_samples, c.gumbel.simulations, calls, flops / c.batch / 1e9, gflops,
                   gflops / sgemm);
        std::fflush(stdout);
      }
      return item;
    }
    const int64_t rows = mppi_case ? network_rows(mppi) : network_rows(c.params, world.is_deterministic());
    if (mppi_case) {  // no one-node-at-a-time reference: MPPI is batched by definition
      const nlohmann::json item = with_timing({{"name", c.name},
                                     {"planner", "mppi"},
                                     {"sampler", c.sampler},
                                     {"b", c.batch},
                                     {"horizon", mppi.horizon},
                                     {"iterations", mppi.iterations},
                                     {"samples", mppi.samples},
                                     {"policy_samples", mppi.policy_samples},
                                     {"elites", std::min(mppi.elites, mppi.samples)},
                                     {"network_rows_per_decision", rows},
                                     {"tree_network_rows_per_decision", network_rows(c.params, world.is_deterministic())}});
      if (!json_output) {
        fmt::print("{:<32} batched {:9.2f}/s  samples {:4d} x {} iterations, H {}  rows/decision {:6d}  calls/search {:3d}  "
                   "GFLOP/decision {:6.3f}  GFLOP/s {:6.1f} ({:.2f} of sgemm)\n",
                   label, batched_per_s, mppi.samples, mppi.iterations, mppi.horizon, rows, calls, flops / c.batch / 1e9,
                   gflops, gflops / sgemm);
        std::fflush(stdout);
      }
      return item;
    }

    const std::string key = fmt::format("{}-{}-{}-{}-{}", c.sampler, c.params.depth, c.params.beam,
                                        c.params.k, dtype);
    if (!reference_cache.count(key)) {
      const ReferenceSearch reference(c.params, models);
      const State one = make_roots(1);
      counter.reset();
      double seconds = 0.0;
      for (int i = 0; i < reference_decisions; ++i) {
        const auto start = std::chrono::steady_clock::now();
        reference.search(one, generator);
        seconds += seconds_since(start);
      }
      reference_cache[key] = {reference_decisions / seconds,
                              static_cast<double>(counter.calls) / reference_decisions};
    }
    const double reference_per_s = reference_cache[key].first;
    const double reference_calls = reference_cache[key].second;
    nlohmann::json item{{"name", c.name},
                        {"planner", "tree"},
                        {"sampler", c.sampler},
                        {"b", c.batch},
                        {"n", c.params.n},
                        {"k", c.params.k},
                        {"depth", c.params.depth},
                        {"beam", c.params.beam},
                        {"n_leaf", c.params.n_leaf},
                        {"lambda", c.params.lambda},
                        {"collapse", c.params.collapse_deterministic},
                        {"network_rows_per_decision", rows},
                        {"reference_per_s", reference_per_s},
                        {"speedup", batched_per_s / reference_per_s},
                        {"network_calls_per_decision", static_cast<double>(calls) / c.batch},
                        {"reference_calls_per_decision", reference_calls}};
    if (!json_output) {
      fmt::print(
          "{:<32} batched {:9.2f}/s  reference {:8.3f}/s  speedup {:7.1f}  calls/search {:3d}  "
          "(reference {:5.0f}/decision)  GFLOP/decision {:6.3f}  GFLOP/s {:6.1f} ({:.2f} of sgemm)\n",
          label, batched_per_s, reference_per_s, batched_per_s / reference_per_s, calls,
          reference_calls,
          flops / c.batch / 1e9, gflops, gflops / sgemm);
      std::fflush(stdout);
    }
    return with_timing(item);
  };
  // Every case in each dtype back to back, so that both see the machine of the same moment; each
  // dtype's decisions/s against the first's is its speedup_vs_first (docs/performance.md).
  for (const auto& c : cases) {
    double first_rate = 0.0;
    for (size_t d = 0; d < dtypes.size(); ++d) {
      nets.set_compute_dtype(dtypes[d]);
      pixel_nets.set_compute_dtype(dtypes[d]);
      nlohmann::json item = measure(c, dtype_names[d]);
      const double rate = item["batched_per_s"].get<double>();
      if (d == 0) batched_rate[c.name] = first_rate = rate;
      item["speedup_vs_first"] = rate / first_rate;
      if (d > 0 && !json_output)
        fmt::print("{:<32} {} / {}: {:.2f}x decisions/s\n", c.name, dtype_names[d], dtype_names[0], rate / first_rate);
      results.push_back(item);
    }
  }
  nets.set_compute_dtype(dtypes.front());
  const double with = batched_rate["gaussian-paper-B16"];
  const double without = batched_rate["gaussian-paper-B16-no-collapse"];
  nlohmann::json report{{"benchmark", "search"},
                        {"dtypes", dtype_names},
                        {"blas", loaded_blas_library()},
                        {"threads", thread_count()},
                        {"sgemm_gflops", sgemm},
                        {"sgemm_shape", "4096x256 @ 256x256 float32"},
                        {"reference_decisions", reference_decisions},
                        {"cases", results},
                        {"collapse", {{"case", "gaussian-paper-B16"},
                                      {"with_per_s", with},
                                      {"without_per_s", without},
                                      {"saving", with / without}}}};
  // MPPI against the tree at matched network rows: decisions/s of each on the same networks.
  nlohmann::json planners = nlohmann::json::array();
  for (int64_t batch : {1, 16}) {
    const double tree = batched_rate[fmt::format("gaussian-paper-B{}", batch)];
    const double mppi = batched_rate[fmt::format("mppi-gaussian-paper-B{}", batch)];
    planners.push_back({{"b", batch}, {"tree_per_s", tree}, {"mppi_per_s", mppi}, {"mppi_over_tree", mppi / tree}});
    if (!json_output)
      fmt::print("matched rows, gaussian paper B={}: tree {:.2f}/s, MPPI {:.2f}/s, MPPI / tree {:.2f}\n", batch, tree, mppi,
                 mppi / tree);
  }
  report["mppi_vs_tree"] = planners;
  if (json_output) {
    std::cout << report.dump(2) << "\n";
  } else {
    fmt::print("sgemm {:.1f} GFLOP/s (4096x256 @ 256x256 float32), {} thread(s), BLAS {}\n", sgemm,
               thread_count(), loaded_blas_library());
    fmt::print("K-collapse (deterministic dynamics, gaussian paper B=16): {:.2f}/s with, {:.2f}/s "
               "without, ratio {:.3f}\n",
               with, without, with / without);
  }
}

// search.budget_ms: decisions of the paper search (random weights) through TreePlanner, as
// QwmPolicy makes them; the second half of the decisions is reported (the first is warm-up).
void run_budget_benchmark(bool json_output, double budget_ms, int decisions, uint64_t seed) {
  torch::manual_seed(seed);
  Networks nets;
  EnsembleCritic critic(nets.critic);
  GaussianActorSampler gaussian(nets.actor);
  ExpoSampler expo(nets.flow, nets.edit, ExpoProposal::Edited);
  DynamicsWorldModel world(nets.dynamics);
  auto generator = at::detail::createCPUGenerator(seed);
  const SearchParams paper;
  nlohmann::json results = nlohmann::json::array();
  for (const auto& [name, sampler, batch] : std::vector<std::tuple<std::string, ActionSampler*, int64_t>>{
           {"gaussian-paper-B1", &gaussian, 1}, {"expo-paper-B1", &expo, 1}, {"gaussian-paper-B16", &gaussian, 16}}) {
    const SearchModels models{sampler, &world, &critic, nullptr};
    TreePlanner search(paper, models, budget_ms);
    State roots;
    {
      c10::InferenceMode guard;
      roots = State(torch::randn({batch, kStateDim}));
    }
    std::vector<double> times;
    std::map<std::tuple<int64_t, int64_t, int64_t, int64_t>, int> rungs;  // (N, D, K, N_leaf): decisions
    for (int i = 0; i < decisions; ++i) {
      const auto start = std::chrono::steady_clock::now();
      search.search(roots, generator);
      const double ms = 1000.0 * seconds_since(start);
      if (2 * i >= decisions) {
        times.push_back(ms);
        const auto& used = search.last_params();
        ++rungs[{used.n, used.depth, used.k, used.n_leaf}];
      }
    }
    std::vector<double> sorted = times;
    std::sort(sorted.begin(), sorted.end());
    const double median = sorted[sorted.size() / 2];
    int within = 0;
    for (double t : times) within += std::abs(t - budget_ms) <= 0.2 * budget_ms;
    const auto common = std::max_element(rungs.begin(), rungs.end(),
                                         [](const auto& a, const auto& b) { return a.second < b.second; });
    nlohmann::json item{{"name", name},
                        {"b", batch},
                        {"budget_ms", budget_ms},
                        {"median_ms", median},
                        {"median_over_budget", median / budget_ms},
                        {"within_20pct", static_cast<double>(within) / times.size()},
                        {"n", std::get<0>(common->first)},
                        {"depth", std::get<1>(common->first)},
                        {"k", std::get<2>(common->first)},
                        {"n_leaf", std::get<3>(common->first)},
                        {"configured_n", paper.n},
                        {"configured_depth", paper.depth},
                        {"decisions", times.size()}};
    results.push_back(item);
    if (!json_output)
      fmt::print("{:<22} budget {:6.2f} ms: median {:7.2f} ms ({:.2f} of budget), {:3.0f} % within 20 %, mostly N {} D {} "
                 "K {} N_leaf {} (configured N {} D {} K {} N_leaf {})\n",
                 name, budget_ms, median, median / budget_ms, 100.0 * within / times.size(), std::get<0>(common->first),
                 std::get<1>(common->first), std::get<2>(common->first), std::get<3>(common->first), paper.n, paper.depth,
                 paper.k, paper.n_leaf);
  }
  if (json_output)
    std::cout << nlohmann::json{{"benchmark", "search-budget"}, {"threads", thread_count()}, {"cases", results}}.dump(2)
              << "\n";
}

const cli::Command bench_search(
    "bench search",
    "time the batched tree search against the node-by-node reference (paper sizes, random "
    "weights)",
    [](CLI::App& cmd) {
      auto json = std::make_shared<bool>(false);
      auto quick = std::make_shared<bool>(false);
      auto diagnostics = std::make_shared<bool>(false);
      auto reference_decisions = std::make_shared<int>(1);
      auto min_seconds = std::make_shared<double>(1.0);
      auto seed = std::make_shared<uint64_t>(0);
      auto budget_ms = std::make_shared<double>(0.0);
      auto budget_decisions = std::make_shared<int>(200);
      auto dtypes = std::make_shared<std::vector<std::string>>(std::vector<std::string>{"float32"});
      cmd.add_flag("--json", *json, "print one JSON object instead of the table");
      cmd.add_option("--budget-ms", *budget_ms,
                     "instead: decisions of the paper search under search.budget_ms = this (N, then K and N_leaf, then D shrink)")
          ->check(CLI::Range(0.001, 1e6));
      cmd.add_option("--budget-decisions", *budget_decisions, "decisions per --budget-ms case (the later half is reported)")
          ->check(CLI::Range(2, 1'000'000));
      cmd.add_flag("--quick", *quick, "only the paper-setting cases");
      cmd.add_flag("--critic-diagnostics", *diagnostics,
                   "only time the critic ensemble against its matmuls and LayerNorm (512 rows)");
      cmd.add_option("--reference-decisions", *reference_decisions,
                     "decisions the reference is timed over (it is slow)")
          ->check(CLI::Range(1, 1000));
      cmd.add_option("--min-seconds", *min_seconds, "minimum timing window per batched case")
          ->check(CLI::Range(0.0, 600.0));
      cmd.add_option("--seed", *seed, "seed of the random weights, states and search");
      bench::add_dtypes_option(cmd, *dtypes, "timed back to back per case, each against the first: speedup_vs_first");
      cmd.callback([=] {
        if (*budget_ms > 0) return run_budget_benchmark(*json, *budget_ms, *budget_decisions, *seed);
        run_benchmark(*json, *reference_decisions, *min_seconds, *seed, *quick, *diagnostics, *dtypes);
      });
    });

}  // namespace
}  // namespace qwm::search
#endif  // QWM_BUILD_BENCH
