#pragma once
// Hand-computable toy ingredients for the search tests. Every output is a fixed function of its
// inputs (no randomness unless the name says so), so the batched kernel and the one-node-at-a-time
// reference see exactly the same candidates whatever order they call in.
//
// States are vectors s [M, 2] (State with one member) or a "pixel" pair State{image [M, 2, 2, 2],
// proprio [M, 2]} whose effective vector is (proprio + mean_hw(image)) / 2; with image and proprio
// both filled with s, the pixel toy computes exactly what the vector toy computes.
#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <vector>

#include "search/interfaces.h"

namespace qwm::search::toy {

constexpr int64_t kDim = 2;  // state and action dimension

inline at::Generator make_generator(uint64_t seed) { return at::detail::createCPUGenerator(seed); }

inline torch::Tensor effective(const State& s) {
  if (s.size() == 1) return s[0];
  return 0.5 * (s[1] + s[0].mean({2, 3}));
}

// Pixel encoding of vector states s [M, 2].
inline State pixel_state(const torch::Tensor& s) {
  auto image = s.view({s.size(0), kDim, 1, 1}).expand({s.size(0), kDim, 2, 2}).contiguous();
  return State(std::vector<torch::Tensor>{image, s.clone()});
}

inline auto options() { return torch::TensorOptions().dtype(torch::kDouble); }

// Candidate i at state s: a_i(s) = base_i + gain * tanh(W_i s), or, with a fixed table, the
// table's rows in order (row i % rows), whatever the state.
struct TableSampler : ActionSampler {
  double gain = 0.4;
  std::vector<std::vector<double>> table;  // optional state-independent candidates
  int calls = 0;

  torch::Tensor sample(const State& states, int64_t n, at::Generator&) override {
    ++calls;
    const auto s = effective(states);
    const int64_t m = s.size(0);
    if (!table.empty()) {
      auto out = torch::empty({n, kDim}, options());
      for (int64_t i = 0; i < n; ++i) {
        for (int64_t j = 0; j < kDim; ++j) out[i][j] = table[i % table.size()][j];
      }
      return out.unsqueeze(0).expand({m, n, kDim}).contiguous();
    }
    auto base = torch::empty({n, kDim}, options());
    auto w = torch::empty({kDim, n, kDim}, options());
    for (int64_t i = 0; i < n; ++i) {
      for (int64_t j = 0; j < kDim; ++j) {
        base[i][j] = 0.6 * std::cos(1.7 * i + 2.1 * j + 0.3);
        for (int64_t c = 0; c < kDim; ++c) w[c][i][j] = std::sin(0.9 * i + 1.3 * j + 0.7 * c + 0.1);
      }
    }
    return base.unsqueeze(0) + gain * torch::tanh(torch::einsum("mc,cij->mij", {s, w}));
  }
};

// Table candidates plus Gaussian noise from the generator (for the seeding tests).
struct NoisySampler : TableSampler {
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override {
    auto a = TableSampler::sample(states, n, generator);
    return a + 0.3 * torch::randn(a.sizes(), generator, options());
  }
};

// s' = s + a + noise_k, noise_k a fixed table (zero when deterministic).
struct LinearWorldModel : WorldModel {
  bool deterministic = true;
  bool use_generator = false;  // noise from the generator instead of the table
  int calls = 0;
  int64_t rows = 0;  // total rows asked for (M * k summed over calls)

  State step(const State& states, const torch::Tensor& actions, int64_t k,
             at::Generator& generator) override {
    ++calls;
    const int64_t m = actions.size(0);
    rows += m * k;
    auto noise = torch::zeros({k, kDim}, options());
    if (use_generator) {
      noise = 0.1 * torch::randn({m, k, kDim}, generator, options());
    } else if (!deterministic) {
      for (int64_t i = 0; i < k; ++i) {
        for (int64_t j = 0; j < kDim; ++j) noise[i][j] = 0.15 * std::cos(1.1 * i + 0.9 * j + 0.5);
      }
      noise = noise.unsqueeze(0);
    } else {
      noise = noise.unsqueeze(0);
    }
    const auto delta = actions.unsqueeze(1) + noise;  // [M, k, 2]
    State out;
    for (const auto& t : states.tensors) {
      auto expanded = t.unsqueeze(1).expand([&] {
        std::vector<int64_t> shape(t.sizes().begin(), t.sizes().end());
        shape.insert(shape.begin() + 1, k);
        return shape;
      }());
      auto d = delta;
      while (d.dim() < expanded.dim()) d = d.unsqueeze(-1);  // image: broadcast over H, W
      out.tensors.push_back(expanded + d);
    }
    return out;
  }
  bool is_deterministic() const override { return deterministic && !use_generator; }
};

// Q(s, a) = -|s + a - g|^2.
struct GoalCritic : Critic {
  std::vector<double> goal{0.7, -0.4};
  int calls = 0;
  torch::Tensor q(const State& states, const torch::Tensor& a) override {
    ++calls;
    const auto g = torch::tensor(goal, options());
    return -(effective(states) + a - g).pow(2).sum(1);
  }
};

// A state value as the critic (search with V): V(s) = -|s - g|^2, whatever the action. It says
// so (reads_actions() false) unless `reads` is set.
struct GoalValue : Critic {
  std::vector<double> goal{0.7, -0.4};
  bool reads = false;
  torch::Tensor q(const State& states, const torch::Tensor&) override {
    return -(effective(states) - torch::tensor(goal, options())).pow(2).sum(1);
  }
  bool reads_actions() const override { return reads; }
};

// A Q that is not a function of s + a.
struct WavyCritic : Critic {
  int calls = 0;
  torch::Tensor q(const State& states, const torch::Tensor& a) override {
    ++calls;
    const auto s = effective(states);
    const auto s0 = s.select(1, 0), s1 = s.select(1, 1), a0 = a.select(1, 0), a1 = a.select(1, 1);
    return torch::sin(3.0 * s0 * a0) + 0.5 * torch::cos(s1 + 2.0 * a1) + 0.2 * a0 - 0.1 * s0 * s0;
  }
};

// r(s, a) = 0.1 (s0 - a1) + 0.05 s1 a0.
struct ToyReward : RewardModel {
  int calls = 0;
  torch::Tensor reward(const State& states, const torch::Tensor& a) override {
    ++calls;
    const auto s = effective(states);
    return 0.1 * (s.select(1, 0) - a.select(1, 1)) + 0.05 * s.select(1, 1) * a.select(1, 0);
  }
};

// A few root states [B, 2].
inline torch::Tensor root_states(int64_t batch) {
  auto s = torch::empty({batch, kDim}, options());
  for (int64_t b = 0; b < batch; ++b) {
    s[b][0] = 0.3 * std::sin(1.3 * b + 0.2) - 0.1;
    s[b][1] = 0.4 * std::cos(0.7 * b + 0.9);
  }
  return s;
}

}  // namespace qwm::search::toy
