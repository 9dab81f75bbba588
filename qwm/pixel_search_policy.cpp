#include "qwm/pixel_search_policy.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>

#include "envs/tasks/libero_language.h"
#include "models/checkpoint.h"
#include "models/module_utils.h"

namespace qwm {

models::VideoWorldModel load_frozen_video_world_model(const std::string& path, const RunConfig& config,
                                                      int64_t proprio_dim, int64_t action_dim,
                                                      const torch::Device& device) {
  if (!std::filesystem::exists(path))
    throw std::runtime_error(fmt::format("video world model '{}' does not exist: train one with `qwm train-vwm`", path));
  auto model = models::load_video_world_model(path);
  const auto& o = model->options();
  const int64_t vocab =
      config.pixel.instruction ? static_cast<int64_t>(envs::tasks::instruction_vocabulary().size()) + 1 : 0;
  std::string mismatch;
  if (o.cameras != config.pixel.cameras) mismatch = "its cameras differ from pixel.cameras";
  else if (o.autoencoder.image_size != config.pixel.image_size)
    mismatch = fmt::format("it predicts {} px frames, pixel.image_size is {}", o.autoencoder.image_size,
                           config.pixel.image_size);
  else if (o.proprio_dim != proprio_dim || o.action_dim != action_dim)
    mismatch = fmt::format("its proprio/action sizes are {}/{}, the task's {}/{}", o.proprio_dim, o.action_dim,
                           proprio_dim, action_dim);
  else if (o.vocab_size != vocab)
    mismatch = "it was trained with pixel.instruction set otherwise";
  if (!mismatch.empty())
    throw std::runtime_error(fmt::format("video world model '{}' does not fit this run: {} (train it with this run's "
                                         "pixel section)", path, mismatch));
  model->set_compute(config.compute.conv());  // compute.*: not saved with the model (docs/performance.md)
  model->to(device);
  model->eval();
  models::set_requires_grad(*model, false);
  return model;
}

PixelSearchPolicy::PixelSearchPolicy(PixelAgent& agent, const RunConfig& config, int64_t proprio_dim,
                                     int64_t action_dim)
    : agent_(agent), at_(config.search.at) {
  if (at_ == SearchAt::None) return;
  if (config.video_world_model.path.empty())
    throw std::invalid_argument(fmt::format(
        "search.at = {} from pixels needs a video world model: set video_world_model.path to a `qwm train-vwm` "
        "checkpoint (or search.at=none)", to_string(at_)));
  if (config.search.planner != search::PlannerKind::Tree)
    throw std::invalid_argument(fmt::format("search.planner = {} runs on state tasks only: from pixels the planner is the tree",
                                            search::to_string(config.search.planner)));
  if (config.pixel.frame_stack != 1)
    throw std::invalid_argument(fmt::format(
        "search.at = {} with pixel.frame_stack = {}: the video world model predicts single frames; use frame_stack 1",
        to_string(at_), config.pixel.frame_stack));
  world_model_ = load_frozen_video_world_model(config.video_world_model.path, config, proprio_dim, action_dim,
                                               agent.device());
  const search::PixelStateLayout layout{world_model_->options().streams()};
  world_ = std::make_unique<search::VideoWorldModelAdapter>(world_model_);
  sampler_ = std::make_unique<search::PixelFeatureSampler>(agent.encoder(), &agent.inner().search_sampler(), layout);
  critic_ = std::make_unique<search::PixelFeatureCritic>(agent.encoder(), &agent.inner().search_critic(), layout);
  planner_ = std::make_unique<search::TreePlanner>(
      config.search.params, search::SearchModels{sampler_.get(), world_.get(), critic_.get()}, config.search.budget_ms);
}

PixelSearchPolicy::~PixelSearchPolicy() = default;

bool PixelSearchPolicy::search_active(ActMode mode) const {
  return mode == ActMode::Sample ? search_when_sampling(at_) : search_when_evaluating(at_);
}

torch::Tensor PixelSearchPolicy::act(const models::PixelObservation& obs, ActMode mode) {
  if (!search_active(mode)) return agent_.act(obs, mode);
  const torch::Tensor anchor = planner_->params().anchor ? agent_.act(obs, mode) : torch::Tensor();
  c10::InferenceMode guard;
  ++search_calls_;
  const auto root = search::make_pixel_root(world_model_, obs.to(agent_.device()));
  return planner_->search(root, agent_.generator(), anchor).action;
}

}  // namespace qwm
