#include "qwm/qwm_policy.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>

#include "models/checkpoint.h"
#include "models/module_utils.h"
#include "search/adapters.h"
#include "search/gumbel_search.h"
#include "search/mppi.h"
#include "search/tree_planner.h"

namespace qwm {

models::DynamicsModel load_frozen_world_model(const std::string& path, int64_t state_dim, int64_t action_dim,
                                              const torch::Device& device, c10::ScalarType compute_dtype) {
  if (!std::filesystem::exists(path))
    throw std::runtime_error(fmt::format("world model '{}' does not exist: train one with `qwm train-wm`", path));
  auto model = models::load_dynamics(path);
  if (model->options().state_dim != state_dim || model->options().action_dim != action_dim)
    throw std::runtime_error(fmt::format(
        "world model '{}' has state/action dims {}/{} but the task has {}/{}: train it on this task's demos",
        path, model->options().state_dim, model->options().action_dim, state_dim, action_dim));
  model->to(device);
  model->eval();
  models::set_requires_grad(*model, false);
  model->set_compute_dtype(compute_dtype);
  return model;
}

QwmPolicy::QwmPolicy(Agent& agent, const SearchConfig& search, std::shared_ptr<search::WorldModel> world_model,
                     int64_t action_dim)
    : agent_(agent),
      at_(search.at),
      params_(search.params),
      world_model_(std::move(world_model)) {
  if (!world_model_) world_model_ = std::make_shared<IdentityWorldModel>();
  search::SearchModels models;
  models.sampler = &agent_.search_sampler();
  models.critic = &agent_.search_critic();
  if (needs_simulator_states()) {
    sampler_view_ = std::make_unique<StateVectorSampler>(agent_.search_sampler());
    critic_view_ = std::make_unique<StateVectorCritic>(agent_.search_critic());
    models.sampler = sampler_view_.get();
    models.critic = critic_view_.get();
  }
  models.world_model = world_model_.get();
  if (search.planner == search::PlannerKind::Tree) {
    planner_ = std::make_unique<search::TreePlanner>(params_, models, search.budget_ms);
    return;
  }
  if (search.planner == search::PlannerKind::Gumbel) {
    planner_ = std::make_unique<search::GumbelPlanner>(search.gumbel, models);
    return;
  }
  auto mppi = search.mppi;
  if (mppi.samples == 0)
    mppi.samples = search::matched_samples(mppi, search::network_rows(params_, world_model_->is_deterministic()));
  planner_ = std::make_unique<search::MppiPlanner>(mppi, models, action_dim);
}

QwmPolicy::QwmPolicy(Agent& agent, const search::SearchParams& params, SearchAt at,
                     std::shared_ptr<search::WorldModel> world_model, double budget_ms)
    : QwmPolicy(agent,
                [&] {
                  SearchConfig search;
                  search.params = params;
                  search.at = at;
                  search.budget_ms = budget_ms;
                  return search;
                }(),
                std::move(world_model), /*action_dim, unused by the tree=*/1) {}

bool QwmPolicy::search_active(ActMode mode) const {
  return mode == ActMode::Sample ? search_when_sampling(at_) : search_when_evaluating(at_);
}

bool QwmPolicy::needs_simulator_states() const {
  return dynamic_cast<const SimulatorWorldModel*>(world_model_.get()) != nullptr;
}

Decision QwmPolicy::decide(const torch::Tensor& obs, ActMode mode, bool with_policy_action,
                           const std::vector<int64_t>& episodes, const torch::Tensor& simulator_states) {
  Decision decision;
  const bool searching = search_active(mode);
  const bool anchored = searching && params_.anchor;
  if (!searching || anchored) {
    decision.policy_action = agent_.act_in_episodes(obs, mode, episodes);
    if (!searching) {
      decision.action = decision.policy_action;
      return decision;
    }
  } else if (with_policy_action) {
    auto& generator = agent_.generator();
    const auto state = generator.get_state();
    decision.policy_action = agent_.act(obs, mode);
    generator.set_state(state);
  }
  c10::InferenceMode guard;
  const auto s = obs.to(agent_.device(), torch::kFloat32);
  ++search_calls_;
  search::PlanContext context;
  if (anchored) context.anchor = decision.policy_action;
  context.episodes = episodes;
  context.explore = mode == ActMode::Sample;
  context.tree_trace = tree_trace_;
  const auto root = simulator_states.defined()
                        ? search::State({s, simulator_states.to(agent_.device(), torch::kFloat64)})
                        : search::State(s);
  decision.search = planner_->plan(root, agent_.generator(), context);
  decision.action = decision.search->action;
  return decision;
}

std::unique_ptr<QwmPolicy> make_policy(const RunConfig& config, Agent& agent, int64_t state_dim,
                                       int64_t action_dim, const EnvFactory& make_env) {
  std::shared_ptr<search::WorldModel> world_model;
  if (config.world_model.kind == WorldModelKind::Identity) {
    world_model = std::make_shared<IdentityWorldModel>();
  } else if (config.world_model.kind == WorldModelKind::Simulator) {
    auto env = make_env ? make_env() : task_env_factory(config)();
    auto simulator = std::make_shared<SimulatorWorldModel>(std::move(env), config.replay.obs_keys);
    if (simulator->state_dim() != state_dim)
      throw std::runtime_error(fmt::format("world_model.kind = simulator: its env gives {}-D states, the agent's are {}-D",
                                           simulator->state_dim(), state_dim));
    world_model = std::move(simulator);
  }
  if (world_model) return std::make_unique<QwmPolicy>(agent, config.search, world_model, action_dim);
  const bool needs_model = config.search.at != SearchAt::None &&
                           (config.search.params.depth > 0 || config.search.planner != search::PlannerKind::Tree);
  if (!config.world_model.path.empty()) {
    world_model = std::make_shared<search::DynamicsWorldModel>(
        load_frozen_world_model(config.world_model.path, state_dim, action_dim, agent.device(),
                                config.compute.dtype));  // compute.dtype: docs/performance.md
  } else if (needs_model) {
    throw std::runtime_error(fmt::format(
        "search.at = {} with {} needs a world model: set world_model.path to a "
        "`qwm train-wm` checkpoint (or search.at=none, or search.depth=0 for best-of-N)",
        to_string(config.search.at),
        config.search.planner != search::PlannerKind::Tree
            ? fmt::format("search.planner = {}", search::to_string(config.search.planner))
            : fmt::format("search.depth = {}", config.search.params.depth)));
  }
  return std::make_unique<QwmPolicy>(agent, config.search, world_model, action_dim);
}

}  // namespace qwm
