// Data-parallel gradients (qwm/gradient_buckets.h), 2 ranks as threads over loopback: after
// backward and finish(), every rank holds the mean of the ranks' gradients, step after step, with
// several buckets, and a parameter that got no gradient counts as zero.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <vector>

#include "on_ranks.h"
#include "qwm/gradient_buckets.h"

namespace qwm {
namespace {

// A small MLP with fixed weights (no global generator: the ranks run as threads) and one
// parameter the loss never uses.
struct Net {
  torch::nn::Sequential layers{torch::nn::Linear(3, 5), torch::nn::Tanh(), torch::nn::Linear(5, 4), torch::nn::Tanh(),
                               torch::nn::Linear(4, 1)};
  torch::Tensor unused = torch::zeros({7}).requires_grad_(true);
  Net() {
    torch::NoGradGuard no_grad;
    int64_t k = 0;
    for (auto& p : layers->parameters()) p.copy_(torch::sin(torch::arange(p.numel()) + 10.0 * ++k).view_as(p));
  }
  std::vector<torch::Tensor> parameters() {
    auto all = layers->parameters();
    all.push_back(unused);
    return all;
  }
  torch::Tensor loss(int rank) {  // rank r's own rows
    const auto x = torch::cos(torch::arange(24.0) * (rank + 1)).view({8, 3});
    return layers->forward(x).pow(2).mean();
  }
};

TEST(GradientBuckets, EveryRankGetsTheMeanOfTheRanksGradients) {
  const auto errors = on_ranks(2, [](ProcessGroup& group) {
    Net net;
    std::vector<std::vector<torch::Tensor>> alone(2);  // each rank's gradients, computed here for both
    for (int r = 0; r < 2; ++r) {
      for (auto& p : net.parameters()) p.mutable_grad() = torch::Tensor();
      net.loss(r).backward();
      for (auto& p : net.parameters()) alone[r].push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    }
    GradientBuckets buckets(group, net.parameters(), 64);  // 16 floats a bucket: several, started during backward
    ASSERT_GT(buckets.buckets(), 2);
    for (int step = 0; step < 2; ++step) {  // the second step checks that the buckets start over
      for (auto& p : net.parameters()) p.mutable_grad() = torch::Tensor();
      net.loss(group.rank()).backward();
      buckets.finish();
      const auto parameters = net.parameters();
      for (size_t i = 0; i < parameters.size(); ++i) {
        ASSERT_TRUE(parameters[i].grad().defined()) << "parameter " << i;
        EXPECT_TRUE(torch::allclose(parameters[i].grad(), (alone[0][i] + alone[1][i]) / 2, 1e-6, 1e-7))
            << "rank " << group.rank() << " step " << step << " parameter " << i;
      }
      EXPECT_TRUE(torch::equal(net.unused.grad(), torch::zeros({7})));
    }
  });
  for (const auto& e : errors) EXPECT_EQ(e, "");
}

}  // namespace
}  // namespace qwm
