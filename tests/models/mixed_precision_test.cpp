// bfloat16 mixed precision of the critic ensemble (compute.dtype; docs/performance.md, "bfloat16
// critic update"): what it may change and what it must not.
//
// - Its forward stays within 1 % of float32 (relative to the size of Q) on known inputs, and only
//   where no autograd graph is built; with grad mode on the forward is float32, bit for bit.
// - One update's loss (1 %), gradients (10 %) and weight change stay within stated bounds of float32's.
// - float32 is the float32 path unchanged: bit-identical to a trainer that never heard of bf16.
// - Parameters, gradients and Adam state stay float32, so checkpoints are float32 and load into a
//   critic in either mode; the bf16 copies follow every change of the weights (a step, a load).
// - Adam + Polyak, fused into one pass in bf16 mode, do float32 mode's arithmetic.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <c10/util/string_utils.h>

#include <sstream>
#include <string>

#include "models/critic_ensemble.h"
#include "models/critic_trainer.h"

namespace qwm::models {
namespace {

// The paper's critic shape at a test's size: LayerNorm, ReLU, three hidden layers.
CriticEnsembleOptions critic_options() {
  CriticEnsembleOptions o;
  o.state_dim = 19;
  o.action_dim = 7;
  o.ensemble_size = 4;
  o.hidden_sizes = {64, 64, 64};
  return o;
}

struct Minibatch {
  torch::Tensor s, a, y;
};

Minibatch minibatch(int64_t rows = 64) {
  return {torch::randn({rows, 19}), torch::rand({rows, 7}) * 2 - 1, torch::randn({rows})};
}

// ||actual - expected|| / ||expected||, Frobenius.
double relative_error(const torch::Tensor& actual, const torch::Tensor& expected) {
  return ((actual - expected).norm() / expected.norm()).item<double>();
}

// A critic and a bit-identical copy with requires_grad on, so two trainers start from one point.
CriticEnsemble copy_of(const CriticEnsemble& critic) {
  CriticEnsemble copy = critic->clone_target();
  for (auto& p : copy->parameters()) p.set_requires_grad(true);
  return copy;
}

std::string saved(const torch::nn::Module& module) {
  torch::serialize::OutputArchive archive;
  module.save(archive);
  std::ostringstream bytes;
  archive.save_to(bytes);
  return bytes.str();
}

void load(torch::nn::Module& module, const std::string& bytes) {
  torch::serialize::InputArchive archive;
  std::istringstream stream(bytes);
  archive.load_from(stream);
  module.load(archive);
}

TEST(Bfloat16Critic, ForwardIsWithinOnePercentOfFloat32) {
  torch::manual_seed(11);
  CriticEnsemble critic(critic_options());
  const Minibatch b = minibatch(256);
  torch::Tensor q32, q16, members32, members16, mean32, mean16;
  const torch::Tensor members = torch::tensor({2, 0}, torch::kLong);
  {
    c10::InferenceMode guard;
    q32 = critic->forward(b.s, b.a);
    members32 = critic->forward_members(b.s, b.a, members);
    mean32 = critic->mean(b.s, b.a);
    critic->network()->set_compute_dtype(torch::kBFloat16);
    q16 = critic->forward(b.s, b.a);
    members16 = critic->forward_members(b.s, b.a, members);
    mean16 = critic->mean(b.s, b.a);
  }
  EXPECT_EQ(q16.scalar_type(), torch::kFloat32);  // the output is float32
  EXPECT_FALSE(torch::equal(q16, q32));           // and it did take the bf16 path
  EXPECT_LT(relative_error(q16, q32), 1e-2);
  EXPECT_LT((q16 - q32).abs().max().item<double>(), 2e-2 * q32.abs().max().item<double>());
  EXPECT_LT(relative_error(members16, members32), 1e-2);
  EXPECT_LT(relative_error(mean16, mean32), 1e-2);
}

TEST(Bfloat16Critic, ForwardWithGradModeOnStaysFloat32BitForBit) {
  torch::manual_seed(12);
  CriticEnsemble critic(critic_options());
  const Minibatch b = minibatch();
  const torch::Tensor before = critic->forward(b.s, b.a);
  critic->network()->set_compute_dtype(torch::kBFloat16);
  EXPECT_TRUE(torch::equal(critic->forward(b.s, b.a), before));  // autograd's path: float32
  critic->network()->set_compute_dtype(torch::kFloat32);
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::equal(critic->forward(b.s, b.a), before));  // and float32 again without it
}

TEST(Bfloat16Critic, OneUpdateStaysWithinBoundsOfFloat32) {
  torch::manual_seed(13);
  CriticEnsemble start(critic_options());
  CriticEnsemble online32 = copy_of(start), online16 = copy_of(start);
  CriticTrainer trainer32(online32, start->clone_target(), torch::optim::AdamOptions(1e-3));
  CriticTrainer trainer16(online16, start->clone_target(), torch::optim::AdamOptions(1e-3), torch::kBFloat16);
  const Minibatch b = minibatch(256);

  // The loss and the gradients of one step.
  const auto step32 = trainer32.compute_gradients(b.s, b.a, b.y);
  const auto step16 = trainer16.compute_gradients(b.s, b.a, b.y);
  EXPECT_NEAR(step16.loss.item<double>(), step32.loss.item<double>(), 1e-2 * step32.loss.item<double>());
  EXPECT_NEAR(step16.q_mean.item<double>(), step32.q_mean.item<double>(), 1e-2);
  // Gradients: within 10 %. Rounding each layer's output to bf16 before LayerNorm, whose backward
  // subtracts two projections, costs the first layers most: torch.autocast("cpu", bfloat16) on the
  // same network is off by 3 % to 9 % in the first layer's weight gradient as well.
  ASSERT_EQ(trainer16.gradients().size(), trainer32.gradients().size());
  for (size_t i = 0; i < trainer32.gradients().size(); ++i) {
    EXPECT_EQ(trainer16.gradients()[i].scalar_type(), torch::kFloat32);
    EXPECT_LT(relative_error(trainer16.gradients()[i], trainer32.gradients()[i]), 0.1) << "gradient " << i;
  }

  // The weight change of Adam's step. Adam's first step is about lr * sign(gradient), so entries
  // whose gradient is near zero may move the other way; the change as a whole points the same way.
  const auto weights_before = start->parameters();
  trainer32.apply(0.005);
  trainer16.apply(0.005);
  const auto after32 = online32->parameters(), after16 = online16->parameters();
  for (size_t i = 0; i < after32.size(); ++i) {
    EXPECT_EQ(after16[i].scalar_type(), torch::kFloat32) << "master weights stay float32";
    const torch::Tensor change32 = after32[i] - weights_before[i], change16 = after16[i] - weights_before[i];
    const double cosine = (change32 * change16).sum().item<double>() /
                          (change32.norm() * change16.norm()).item<double>();
    EXPECT_GT(cosine, 0.9) << "parameter " << i;
    EXPECT_LT(relative_error(change16, change32), 0.5) << "parameter " << i;
    EXPECT_NEAR(change16.abs().max().item<double>(), 1e-3, 1e-4) << "Adam's step is lr in both";
  }
}

TEST(Bfloat16Critic, TenUpdatesTrackFloat32) {
  torch::manual_seed(14);
  CriticEnsemble start(critic_options());
  CriticEnsemble online32 = copy_of(start), online16 = copy_of(start);
  CriticEnsemble target32 = start->clone_target(), target16 = start->clone_target();
  CriticTrainer trainer32(online32, target32, torch::optim::AdamOptions(1e-3));
  CriticTrainer trainer16(online16, target16, torch::optim::AdamOptions(1e-3), torch::kBFloat16);
  const Minibatch b = minibatch(256);  // one batch, so the loss falls
  double first_loss = 0, last32 = 0, last16 = 0;
  for (int i = 0; i < 10; ++i) {
    const auto step32 = trainer32.step(b.s, b.a, b.y, 0.1);
    const auto step16 = trainer16.step(b.s, b.a, b.y, 0.1);
    if (i == 0) first_loss = step32.loss.item<double>();
    last32 = step32.loss.item<double>();
    last16 = step16.loss.item<double>();
  }
  EXPECT_LT(last16, first_loss);
  EXPECT_NEAR(last16, last32, 1e-2 * last32);
  const auto p32 = online32->parameters(), p16 = online16->parameters(), p0 = start->parameters();
  const auto t32 = target32->parameters(), t16 = target16->parameters();
  for (size_t i = 0; i < p32.size(); ++i) {
    EXPECT_LT(relative_error(p16[i] - p0[i], p32[i] - p0[i]), 0.5) << "online parameter " << i;
    EXPECT_LT(relative_error(t16[i] - p0[i], t32[i] - p0[i]), 0.5) << "target parameter " << i;
  }
}

// Without LayerNorm (and with another activation for the forward) the bf16 path is plain ATen ops
// instead of the fused CPU rows; the same bounds hold.
TEST(Bfloat16Critic, TheUnfusedPathHoldsTheSameBounds) {
  for (const Activation activation : {Activation::ReLU, Activation::SiLU}) {
    torch::manual_seed(19);
    CriticEnsembleOptions options = critic_options();
    options.layer_norm = false;
    options.activation = activation;
    CriticEnsemble critic(options);
    const Minibatch b = minibatch(256);
    torch::Tensor q32, q16;
    {
      c10::InferenceMode guard;
      q32 = critic->forward(b.s, b.a);
      critic->network()->set_compute_dtype(torch::kBFloat16);
      q16 = critic->forward(b.s, b.a);
      critic->network()->set_compute_dtype(torch::kFloat32);
    }
    EXPECT_FALSE(torch::equal(q16, q32));
    EXPECT_LT(relative_error(q16, q32), 1e-2) << activation_name(activation);
    if (activation != Activation::ReLU) continue;  // the hand-written backward is ReLU's
    CriticEnsemble online32 = copy_of(critic), online16 = copy_of(critic);
    CriticTrainer trainer32(online32, critic->clone_target(), torch::optim::AdamOptions(1e-3));
    CriticTrainer trainer16(online16, critic->clone_target(), torch::optim::AdamOptions(1e-3), torch::kBFloat16);
    const auto step32 = trainer32.compute_gradients(b.s, b.a, b.y);
    const auto step16 = trainer16.compute_gradients(b.s, b.a, b.y);
    EXPECT_NEAR(step16.loss.item<double>(), step32.loss.item<double>(), 1e-2 * step32.loss.item<double>());
    for (size_t i = 0; i < trainer32.gradients().size(); ++i)
      EXPECT_LT(relative_error(trainer16.gradients()[i], trainer32.gradients()[i]), 0.1) << "gradient " << i;
  }
}

TEST(Bfloat16Critic, Float32IsTheUnchangedPath) {
  torch::manual_seed(15);
  CriticEnsemble start(critic_options());
  CriticEnsemble plain = copy_of(start), explicit32 = copy_of(start);
  CriticEnsemble plain_target = start->clone_target(), explicit_target = start->clone_target();
  CriticTrainer before(plain, plain_target, torch::optim::AdamOptions(1e-3));  // as before the switch
  CriticTrainer after(explicit32, explicit_target, torch::optim::AdamOptions(1e-3), torch::kFloat32);
  for (int i = 0; i < 3; ++i) {
    const Minibatch b = minibatch();
    const auto one = before.step(b.s, b.a, b.y, 0.1), two = after.step(b.s, b.a, b.y, 0.1);
    EXPECT_TRUE(torch::equal(one.loss, two.loss));
  }
  const auto a = plain->parameters(), b = explicit32->parameters();
  const auto ta = plain_target->parameters(), tb = explicit_target->parameters();
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(torch::equal(a[i], b[i])) << "online parameter " << i;
    EXPECT_TRUE(torch::equal(ta[i], tb[i])) << "target parameter " << i;
  }
  EXPECT_EQ(explicit32->network()->compute_dtype(), torch::kFloat32);
}

// In bfloat16 mode Adam + Polyak run as one fused float32 pass on the CPU: the same arithmetic as
// the float32 mode's op sequence, to float32 rounding, given the same gradients.
TEST(Bfloat16Critic, FusedAdamAndPolyakDoTheFloat32Arithmetic) {
  torch::manual_seed(18);
  CriticEnsemble start(critic_options());
  CriticEnsemble online32 = copy_of(start), online16 = copy_of(start);
  CriticEnsemble target32 = start->clone_target(), target16 = start->clone_target();
  CriticTrainer trainer32(online32, target32, torch::optim::AdamOptions(1e-2));
  CriticTrainer trainer16(online16, target16, torch::optim::AdamOptions(1e-2), torch::kBFloat16);
  for (int step = 0; step < 3; ++step) {
    for (size_t i = 0; i < trainer32.gradients().size(); ++i) {
      const torch::Tensor g = torch::randn(trainer32.gradients()[i].sizes());
      trainer32.gradients()[i].copy_(g);
      trainer16.gradients()[i].copy_(g);
    }
    trainer32.apply(0.1);
    trainer16.apply(0.1);
  }
  const auto p32 = online32->parameters(), p16 = online16->parameters();
  const auto t32 = target32->parameters(), t16 = target16->parameters();
  for (size_t i = 0; i < p32.size(); ++i) {
    EXPECT_TRUE(torch::allclose(p16[i], p32[i], 1e-5, 1e-6)) << "online " << i;
    EXPECT_TRUE(torch::allclose(t16[i], t32[i], 1e-5, 1e-6)) << "target " << i;
    const auto key = [](const torch::Tensor& p) { return c10::guts::to_string(p.unsafeGetTensorImpl()); };
    const auto& a = static_cast<const torch::optim::AdamParamState&>(*trainer32.optimizer().state().at(key(p32[i])));
    const auto& b = static_cast<const torch::optim::AdamParamState&>(*trainer16.optimizer().state().at(key(p16[i])));
    EXPECT_TRUE(torch::allclose(b.exp_avg(), a.exp_avg(), 1e-5, 1e-7)) << "exp_avg " << i;
    EXPECT_TRUE(torch::allclose(b.exp_avg_sq(), a.exp_avg_sq(), 1e-5, 1e-7)) << "exp_avg_sq " << i;
    EXPECT_EQ(b.step(), 3);
  }
}

TEST(Bfloat16Critic, TheBf16CopiesFollowEveryStepOfTheTrainer) {
  torch::manual_seed(16);
  CriticEnsemble online(critic_options());
  CriticEnsemble target = online->clone_target();
  CriticTrainer trainer(online, target, torch::optim::AdamOptions(1e-2), torch::kBFloat16);
  EXPECT_EQ(online->network()->compute_dtype(), torch::kBFloat16);
  EXPECT_EQ(target->network()->compute_dtype(), torch::kBFloat16);
  const Minibatch b = minibatch();
  for (int i = 0; i < 3; ++i) {
    {
      torch::NoGradGuard no_grad;
      target->forward(b.s, b.a);  // a TD target between steps: the target's copies are made now
    }
    trainer.step(b.s, b.a, b.y, 0.5);
    // A fresh bf16 critic with the same float32 weights gives the same bf16 forward: no stale copy.
    for (auto* network : {&online, &target}) {
      CriticEnsemble fresh = (*network)->clone_target();
      fresh->network()->set_compute_dtype(torch::kBFloat16);
      c10::InferenceMode guard;
      EXPECT_TRUE(torch::equal((*network)->forward(b.s, b.a), fresh->forward(b.s, b.a))) << "step " << i;
    }
  }
}

TEST(Bfloat16Critic, CheckpointsStayFloat32AndLoadInEitherMode) {
  torch::manual_seed(17);
  CriticEnsemble online(critic_options());
  CriticTrainer trainer(online, online->clone_target(), torch::optim::AdamOptions(1e-2), torch::kBFloat16);
  const Minibatch b = minibatch();
  for (int i = 0; i < 2; ++i) trainer.step(b.s, b.a, b.y, 0.1);
  for (const auto& p : online->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat32);
  for (const auto& state : trainer.optimizer().state()) {
    const auto& adam = static_cast<const torch::optim::AdamParamState&>(*state.second);
    EXPECT_EQ(adam.exp_avg().scalar_type(), torch::kFloat32);
    EXPECT_EQ(adam.exp_avg_sq().scalar_type(), torch::kFloat32);
  }
  const std::string bytes = saved(*online);

  // Into a float32 critic: the same float32 forward as the saved one.
  CriticEnsemble into32(critic_options());
  load(*into32, bytes);
  EXPECT_TRUE(torch::equal(into32->forward(b.s, b.a), online->forward(b.s, b.a)));  // grad mode: float32

  // Into a bf16 critic that has already made copies of its old weights: they are remade.
  CriticEnsemble into16(critic_options());
  into16->network()->set_compute_dtype(torch::kBFloat16);
  {
    c10::InferenceMode guard;
    into16->forward(b.s, b.a);
  }
  load(*into16, bytes);
  c10::InferenceMode guard;
  EXPECT_TRUE(torch::equal(into16->forward(b.s, b.a), online->forward(b.s, b.a)));
  EXPECT_LT(relative_error(into16->forward(b.s, b.a), into32->forward(b.s, b.a)), 1e-2);
}

TEST(Bfloat16Critic, RejectsOtherDtypes) {
  CriticEnsemble critic(critic_options());
  EXPECT_THROW(critic->network()->set_compute_dtype(torch::kHalf), std::invalid_argument);
  EXPECT_THROW(CriticTrainer(critic, critic->clone_target(), torch::optim::AdamOptions(1e-3), torch::kFloat64),
               std::invalid_argument);
}

}  // namespace
}  // namespace qwm::models
