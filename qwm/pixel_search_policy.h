#pragma once
// QWM from pixels: a PixelAgent + a frozen video world model + the tree planner over pixel states
// (docs/search.md "From pixels"). As QwmPolicy for the state tasks, it decides per call whether the
// search chooses the action (search.at); it only chooses actions, and nothing the world model
// predicts reaches the replay or a TD target.
#include <torch/types.h>

#include <memory>
#include <string>

#include "models/video_world_model.h"
#include "qwm/pixel_agent.h"
#include "qwm/run_config.h"
#include "search/pixel_adapters.h"
#include "search/tree_planner.h"

namespace qwm {

// Loads a `qwm train-vwm` checkpoint, frozen, on `device`, and checks it against the run: the
// same cameras in the same order, image size, proprio and action sizes, and instruction. Throws
// std::runtime_error naming the file and the mismatch.
models::VideoWorldModel load_frozen_video_world_model(const std::string& path, const RunConfig& config,
                                                      int64_t proprio_dim, int64_t action_dim,
                                                      const torch::Device& device);

class PixelSearchPolicy {
 public:
  // Without a search (search.at = none) this is the agent alone. Throws std::invalid_argument
  // when the search needs a world model and video_world_model.path is empty, or with
  // pixel.frame_stack > 1 (the world model predicts single frames).
  PixelSearchPolicy(PixelAgent& agent, const RunConfig& config, int64_t proprio_dim, int64_t action_dim);
  ~PixelSearchPolicy();

  torch::Tensor act(const models::PixelObservation& obs, ActMode mode);
  bool search_active(ActMode mode) const;
  int64_t search_calls() const { return search_calls_; }
  PixelAgent& agent() { return agent_; }

 private:
  PixelAgent& agent_;
  SearchAt at_;
  models::VideoWorldModel world_model_{nullptr};
  std::unique_ptr<search::WorldModel> world_;
  std::unique_ptr<search::PixelFeatureSampler> sampler_;
  std::unique_ptr<search::PixelFeatureCritic> critic_;
  std::unique_ptr<search::TreePlanner> planner_;
  int64_t search_calls_ = 0;
};

}  // namespace qwm
