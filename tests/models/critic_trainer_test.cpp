// CriticTrainer against the plain LibTorch update it replaces: autograd's gradients, then
// torch::optim::Adam and polyak_update, and checkpoints that either of the two can load.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <sstream>
#include <string>

#include "models/critic_ensemble.h"
#include "models/critic_trainer.h"
#include "models/module_utils.h"

namespace qwm::models {
namespace {

CriticEnsembleOptions small_critic(bool layer_norm = true, Activation activation = Activation::ReLU) {
  CriticEnsembleOptions o;
  o.state_dim = 5;
  o.action_dim = 3;
  o.ensemble_size = 3;
  o.hidden_sizes = {16, 8};
  o.layer_norm = layer_norm;
  o.activation = activation;
  return o;
}

struct Minibatch {
  torch::Tensor s, a, y;
};

Minibatch minibatch(int64_t rows = 7) {
  return {torch::randn({rows, 5}), torch::rand({rows, 3}) * 2 - 1, torch::randn({rows})};
}

// A critic whose LayerNorm gains and shifts are not 1 and 0, so that their gradients are exercised.
CriticEnsemble random_critic(const CriticEnsembleOptions& options) {
  CriticEnsemble critic(options);
  torch::NoGradGuard no_grad;
  for (auto& item : critic->named_parameters())
    if (item.key().find("norm_") != std::string::npos) item.value().uniform_(0.5, 1.5);
  return critic;
}

CriticEnsemble copy_of(const CriticEnsemble& critic) {
  CriticEnsemble copy = critic->clone_target();
  set_requires_grad(*copy, true);
  return copy;
}

// The update before CriticTrainer: autograd, torch::optim::Adam, polyak_update.
struct PlainUpdate {
  CriticEnsemble online, target;
  torch::optim::Adam optimizer;
  PlainUpdate(const CriticEnsemble& start, const CriticEnsemble& start_target, double lr)
      : online(copy_of(start)), target(start_target->clone_target()),
        optimizer(online->parameters(), torch::optim::AdamOptions(lr)) {}
  void step(const Minibatch& b, double tau) {
    const torch::Tensor loss = (online->forward(b.s, b.a) - b.y.unsqueeze(0)).square().mean();
    optimizer.zero_grad();
    loss.backward();
    optimizer.step();
    polyak_update(target, online, tau);
  }
};

void expect_same_parameters(const torch::nn::Module& actual, const torch::nn::Module& expected, const char* what) {
  const auto a = actual.parameters(), e = expected.parameters();
  ASSERT_EQ(a.size(), e.size());
  for (size_t i = 0; i < a.size(); ++i)
    EXPECT_TRUE(torch::allclose(a[i], e[i], 1e-5, 1e-6))
        << what << " parameter " << i << ": largest difference " << (a[i] - e[i]).abs().max().item<double>();
}

// A module's or an optimizer's archive as bytes, and back.
template <class Saveable>
std::string saved(const Saveable& what) {
  torch::serialize::OutputArchive archive;
  what.save(archive);
  std::ostringstream bytes;
  archive.save_to(bytes);
  return bytes.str();
}
template <class Loadable>
void load(Loadable& into, const std::string& bytes) {
  torch::serialize::InputArchive archive;
  std::istringstream stream(bytes);
  archive.load_from(stream);
  into.load(archive);
}

void expect_gradients_of_autograd(const CriticEnsembleOptions& options) {
  torch::manual_seed(3);
  CriticEnsemble critic = random_critic(options);
  CriticEnsemble reference = copy_of(critic);
  CriticTrainer trainer(critic, critic->clone_target(), torch::optim::AdamOptions(1e-3));
  const Minibatch b = minibatch();
  const auto result = trainer.compute_gradients(b.s, b.a, b.y);

  const torch::Tensor q = reference->forward(b.s, b.a);
  const torch::Tensor loss = (q - b.y.unsqueeze(0)).square().mean();
  loss.backward();
  EXPECT_NEAR(result.loss.item<double>(), loss.item<double>(), 1e-6);
  EXPECT_NEAR(result.q_mean.item<double>(), q.mean().item<double>(), 1e-6);
  const auto expected = reference->parameters();
  ASSERT_EQ(trainer.gradients().size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i)
    EXPECT_TRUE(torch::allclose(trainer.gradients()[i], expected[i].grad(), 1e-5, 1e-6))
        << "gradient " << i << ": largest difference "
        << (trainer.gradients()[i] - expected[i].grad()).abs().max().item<double>();
}

TEST(CriticTrainer, HandWrittenBackwardGivesAutogradsGradients) {
  expect_gradients_of_autograd(small_critic(/*layer_norm=*/true));
  expect_gradients_of_autograd(small_critic(/*layer_norm=*/false));
}

TEST(CriticTrainer, OtherActivationsUseAutogradIntoTheSameBuffer) {
  expect_gradients_of_autograd(small_critic(true, Activation::SiLU));
}

TEST(CriticTrainer, InputsThatRequireAGradientGetIt) {
  // A pixel encoder in front of the critic learns through the critic's loss.
  torch::manual_seed(6);
  CriticEnsemble critic = random_critic(small_critic());
  CriticEnsemble reference = copy_of(critic);
  CriticTrainer trainer(critic, critic->clone_target(), torch::optim::AdamOptions(1e-3));
  const Minibatch b = minibatch();
  const torch::Tensor features = b.s.clone().requires_grad_(true), reference_features = b.s.clone().requires_grad_(true);
  trainer.compute_gradients(features, b.a, b.y);
  (reference->forward(reference_features, b.a) - b.y.unsqueeze(0)).square().mean().backward();
  ASSERT_TRUE(features.grad().defined());
  EXPECT_TRUE(torch::allclose(features.grad(), reference_features.grad(), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(trainer.gradients()[0], reference->parameters()[0].grad(), 1e-5, 1e-6));
}

TEST(CriticTrainer, StepIsAdamThenPolyak) {
  torch::manual_seed(4);
  CriticEnsemble critic = random_critic(small_critic());
  CriticEnsemble target = critic->clone_target();
  PlainUpdate plain(critic, target, 1e-2);
  CriticTrainer trainer(critic, target, torch::optim::AdamOptions(1e-2));
  for (int i = 0; i < 4; ++i) {
    const Minibatch b = minibatch();
    trainer.step(b.s, b.a, b.y, 0.25);
    plain.step(b, 0.25);
  }
  expect_same_parameters(*critic, *plain.online, "online");
  expect_same_parameters(*target, *plain.target, "target");
  // The Adam state is torch's, step count included.
  for (const auto& p : critic->parameters()) {
    const auto& state = static_cast<const torch::optim::AdamParamState&>(
        *trainer.optimizer().state().at(c10::guts::to_string(p.unsafeGetTensorImpl())));
    EXPECT_EQ(state.step(), 4);
  }
}

TEST(CriticTrainer, CheckpointsMoveBothWaysBetweenItAndTorchAdam) {
  torch::manual_seed(5);
  CriticEnsemble start = random_critic(small_critic());
  PlainUpdate plain(start, start->clone_target(), 1e-2);
  for (int i = 0; i < 2; ++i) plain.step(minibatch(), 0.1);

  // A torch::optim::Adam checkpoint resumed by a CriticTrainer over differently initialised networks.
  CriticEnsemble critic(small_critic()), target = critic->clone_target();
  CriticTrainer trainer(critic, target, torch::optim::AdamOptions(1e-2));
  load(*critic, saved(*plain.online));
  load(*target, saved(*plain.target));
  load(trainer.optimizer(), saved(plain.optimizer));
  for (int i = 0; i < 2; ++i) {
    const Minibatch b = minibatch();
    trainer.step(b.s, b.a, b.y, 0.1);
    plain.step(b, 0.1);
  }
  expect_same_parameters(*critic, *plain.online, "online after resuming torch's checkpoint");
  expect_same_parameters(*target, *plain.target, "target after resuming torch's checkpoint");

  // And the CriticTrainer's checkpoint resumed by torch::optim::Adam.
  const CriticEnsemble fresh(small_critic()), fresh_target(small_critic());
  PlainUpdate resumed(fresh, fresh_target, 1e-2);
  load(*resumed.online, saved(*critic));
  load(*resumed.target, saved(*target));
  load(resumed.optimizer, saved(trainer.optimizer()));
  const Minibatch b = minibatch();
  trainer.step(b.s, b.a, b.y, 0.1);
  resumed.step(b, 0.1);
  expect_same_parameters(*resumed.online, *critic, "online after torch resumed the trainer's checkpoint");
}

TEST(CriticTrainer, RejectsBadShapesAndTau) {
  CriticEnsemble critic(small_critic());
  CriticTrainer trainer(critic, critic->clone_target(), torch::optim::AdamOptions(1e-3));
  const Minibatch b = minibatch(4);
  try {
    trainer.step(b.s, b.a, torch::randn({4, 1}), 0.1);
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("q_target [B]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(trainer.step(torch::randn({4, 6}), b.a, b.y, 0.1), std::invalid_argument);
  EXPECT_THROW(trainer.step(b.s, b.a, b.y, 1.5), std::invalid_argument);
  EXPECT_THROW(CriticTrainer(critic, critic->clone_target(), torch::optim::AdamOptions(1e-3).weight_decay(0.1)),
               std::invalid_argument);
}

}  // namespace
}  // namespace qwm::models
