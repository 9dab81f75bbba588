#include "qwm/ranking_quality.h"

#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "qwm/agent.h"
#include "qwm/qwm_policy.h"  // load_frozen_world_model
#include "search/adapters.h"
#include "qwm/trainer.h"  // observation_vector
#include "qwm/world_model_bounds.h"

namespace qwm {

namespace {

// Values this close are equal: float32 networks give identical inputs slightly different outputs
// in different rows of a batch, which must not count as a ranking.
bool nearly_equal(double a, double b) { return std::abs(a - b) <= 1e-6 * std::max({1.0, std::abs(a), std::abs(b)}); }

std::vector<double> ranks_of(const std::vector<double>& values) {
  std::vector<size_t> order(values.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return values[a] < values[b]; });
  std::vector<double> ranks(values.size());
  for (size_t i = 0; i < order.size();) {
    size_t j = i;
    while (j + 1 < order.size() && nearly_equal(values[order[j + 1]], values[order[i]])) ++j;
    for (size_t t = i; t <= j; ++t) ranks[order[t]] = (static_cast<double>(i) + static_cast<double>(j)) / 2;
    i = j + 1;
  }
  return ranks;
}

std::vector<double> to_vector(const torch::Tensor& t) {
  const auto c = t.to(torch::kCPU, torch::kDouble).contiguous();
  return {c.data_ptr<double>(), c.data_ptr<double>() + c.numel()};
}

size_t argmax(const std::vector<double>& v) { return static_cast<size_t>(std::max_element(v.begin(), v.end()) - v.begin()); }

// V(s1) per row: the mean of Q(s1, a') over `draws` sampler draws, every row drawn from the same
// generator state (common random numbers: the rows differ by their states, not by their draws).
// The generator is left as it was.
std::vector<double> next_state_values(Agent& agent, const torch::Tensor& next_states, int draws, at::Generator& g) {
  const auto start = g.get_state();
  std::vector<torch::Tensor> actions;
  for (int64_t i = 0; i < next_states.size(0); ++i) {
    g.set_state(start);
    actions.push_back(agent.search_sampler().sample(search::State(next_states.slice(0, i, i + 1)), draws, g)[0]);
  }
  g.set_state(start);
  const search::State s1(next_states);
  const auto q = agent.search_critic().q(s1.repeat_interleave(draws), torch::cat(actions));
  return to_vector(q.reshape({next_states.size(0), draws}).mean(1));
}

// Monte-Carlo returns of root candidates from a simulator state, N x rollouts envs stepped together.
class ReturnEstimator {
 public:
  ReturnEstimator(const EnvFactory& make_env, std::vector<std::string> obs_keys, const RankingOptions& o)
      : obs_keys_(std::move(obs_keys)), o_(o) {
    for (int i = 0; i < o.candidates * o.rollouts; ++i) envs_.push_back(make_env());
    if (!envs_.empty()) {
      state_size_ = static_cast<int64_t>(envs_[0]->get_state().size());
      width_ = static_cast<int64_t>(simulator_state(*envs_[0]).size());
    }
  }

  // G of each candidate [N, A] from the simulator state `row` [F]: the mean over all rollouts, then
  // over the first half and over the second half of them.
  struct Returns {
    std::vector<double> all, first_half, second_half;
  };
  Returns returns(Agent& agent, const torch::Tensor& row, const torch::Tensor& actions) {
    const auto a = actions.to(torch::kCPU, torch::kDouble).contiguous();
    const auto r = row.to(torch::kDouble).contiguous();
    const int64_t action_dim = a.size(1);
    std::vector<double> g(envs_.size(), 0.0);
    std::vector<size_t> running;
    std::vector<envs::Observation> obs(envs_.size());
    auto take = [&](size_t e, const std::vector<double>& action, int t) {
      auto result = envs_[e]->step(action);
      if (result.success) g[e] = std::pow(o_.gamma, t);
      else if (!(result.terminated || result.truncated || result.unstable)) {
        obs[e] = std::move(result.obs);
        running.push_back(e);
      }
    };
    for (size_t e = 0; e < envs_.size(); ++e) {
      envs_[e]->reset(0);
      restore_simulator_state(*envs_[e], r.data_ptr<double>(), state_size_, width_);
      const double* candidate = a.data_ptr<double>() + static_cast<int64_t>(e / o_.rollouts) * action_dim;
      take(e, {candidate, candidate + action_dim}, 0);
    }
    for (int t = 1; t < o_.rollout_horizon && !running.empty(); ++t) {
      std::vector<torch::Tensor> rows;
      for (size_t e : running) rows.push_back(torch::tensor(observation_vector(obs[e], obs_keys_)));
      const auto acted = agent.act(torch::stack(rows).to(agent.device()), ActMode::Eval).to(torch::kCPU, torch::kDouble);
      const auto now = std::move(running);
      running.clear();
      for (size_t i = 0; i < now.size(); ++i) take(now[i], to_vector(acted[static_cast<int64_t>(i)]), t);
    }
    const size_t n = static_cast<size_t>(o_.candidates), per = static_cast<size_t>(o_.rollouts), half = per / 2;
    Returns out{std::vector<double>(n, 0.0), std::vector<double>(n, 0.0), std::vector<double>(n, 0.0)};
    for (size_t e = 0; e < envs_.size(); ++e) {
      out.all[e / per] += g[e] / static_cast<double>(per);
      if (half > 0) (e % per < half ? out.first_half : out.second_half)[e / per] += g[e];
    }
    return out;
  }

 private:
  std::vector<std::unique_ptr<envs::Env>> envs_;
  int64_t state_size_ = 0, width_ = 0;  // of a simulator state row (restore_simulator_state)
  std::vector<std::string> obs_keys_;
  RankingOptions o_;
};

// What one state adds to the sums.
struct StateMeasure {
  bool tied = false;
  double spearman = 0, depth0_spearman = 0, top1 = 0, regret = 0, difference_error = 0, true_spread = 0;
  double model_mse = 0, copy_mse = 0;
  bool returns_differ = false;
  double critic_return_spearman = 0, oracle_return_spearman = 0, model_return_spearman = 0;
  double critic_return_regret = 0, mean_return = 0, return_split_spearman = 0, noise_return_spearman = 0;
};

// The fields averaged over the states whose candidates' returns differ, each listed once: add,
// average and to_json walk this table.
struct ReturnField {
  const char* name;
  double RankingReport::*report;
  double StateMeasure::*state;
};
const ReturnField kReturnFields[] = {
    {"critic_return_spearman", &RankingReport::critic_return_spearman, &StateMeasure::critic_return_spearman},
    {"oracle_return_spearman", &RankingReport::oracle_return_spearman, &StateMeasure::oracle_return_spearman},
    {"model_return_spearman", &RankingReport::model_return_spearman, &StateMeasure::model_return_spearman},
    {"critic_return_regret", &RankingReport::critic_return_regret, &StateMeasure::critic_return_regret},
    {"mean_return", &RankingReport::mean_return, &StateMeasure::mean_return},
    {"return_split_spearman", &RankingReport::return_split_spearman, &StateMeasure::return_split_spearman},
    {"noise_return_spearman", &RankingReport::noise_return_spearman, &StateMeasure::noise_return_spearman},
};

void judge_by_returns(StateMeasure& m, const ReturnEstimator::Returns& returns, const std::vector<double>& q0,
                      const std::vector<double>& v_true, const std::vector<double>& v_model) {
  const auto& g = returns.all;
  m.return_split_spearman = spearman_correlation(returns.first_half, returns.second_half);
  m.returns_differ = !nearly_equal(*std::max_element(g.begin(), g.end()), *std::min_element(g.begin(), g.end()));
  m.mean_return = std::accumulate(g.begin(), g.end(), 0.0) / static_cast<double>(g.size());
  m.critic_return_spearman = spearman_correlation(q0, g);
  m.oracle_return_spearman = spearman_correlation(v_true, g);
  m.model_return_spearman = spearman_correlation(v_model, g);
  std::vector<double> less_noise(g.size());
  for (size_t i = 0; i < g.size(); ++i) less_noise[i] = -static_cast<double>(i);
  m.noise_return_spearman = spearman_correlation(less_noise, g);
  m.critic_return_regret = g[argmax(g)] - g[argmax(q0)];
}

StateMeasure measure_state(Agent& agent, search::WorldModel& model, SimulatorWorldModel& oracle,
                           ReturnEstimator* estimator, const torch::Tensor& state, const torch::Tensor& simulator,
                           const RankingOptions& o, at::Generator& g) {
  const int64_t n = o.candidates;
  const search::State root({state.unsqueeze(0), simulator.unsqueeze(0)});
  auto actions = agent.search_sampler().sample(search::State(state.unsqueeze(0)), n, g)[0];  // [N, A]
  if (o.candidate_noise > 0) actions = noise_ladder(actions, o.candidate_noise, g);
  const auto roots = root.repeat_interleave(n);
  const auto truth = oracle.step(roots, actions, 1, g).flatten_batch(2)[0];
  // Only the oracle reads the simulator member; the other models take the state vectors alone.
  const bool is_oracle = dynamic_cast<SimulatorWorldModel*>(&model) != nullptr;
  const auto predicted = model.step(is_oracle ? roots : search::State(roots[0]), actions, 1, g).flatten_batch(2)[0];
  const auto v_true = next_state_values(agent, truth, o.value_draws, g);
  const auto v_model = next_state_values(agent, predicted, o.value_draws, g);  // the same draws a'
  const auto q0 = to_vector(agent.search_critic().q(search::State(roots[0]), actions));

  StateMeasure m;
  m.model_mse = (predicted - truth).pow(2).mean().item<double>();
  m.copy_mse = (roots[0] - truth).pow(2).mean().item<double>();
  const double true_mean = std::accumulate(v_true.begin(), v_true.end(), 0.0) / n;
  const double model_mean = std::accumulate(v_model.begin(), v_model.end(), 0.0) / n;
  for (int64_t i = 0; i < n; ++i) {
    m.difference_error += std::abs((v_model[i] - model_mean) - (v_true[i] - true_mean)) / n;
    m.true_spread += std::abs(v_true[i] - true_mean) / n;
  }
  m.tied = nearly_equal(*std::max_element(v_true.begin(), v_true.end()), *std::min_element(v_true.begin(), v_true.end()));
  m.spearman = spearman_correlation(v_model, v_true);
  m.depth0_spearman = spearman_correlation(q0, v_true);
  m.top1 = argmax(v_model) == argmax(v_true) ? 1 : 0;
  m.regret = v_true[argmax(v_true)] - v_true[argmax(v_model)];
  if (estimator != nullptr) judge_by_returns(m, estimator->returns(agent, simulator, actions), q0, v_true, v_model);
  return m;
}

void add(RankingReport& r, const StateMeasure& m) {
  r.model_mse += m.model_mse;
  r.copy_mse += m.copy_mse;
  r.difference_error += m.difference_error;
  r.true_spread += m.true_spread;
  ++r.states;
  if (m.returns_differ) {
    ++r.return_states;
    for (const auto& field : kReturnFields) r.*field.report += m.*field.state;
  }
  if (m.tied) {
    ++r.tied_states;
    return;
  }
  r.spearman += m.spearman;
  r.depth0_spearman += m.depth0_spearman;
  r.top1 += m.top1;
  r.regret += m.regret;
}

void average(RankingReport& r) {
  const double all = std::max(r.states, 1), ranked = std::max(r.states - r.tied_states, 1);
  for (double* sum : {&r.model_mse, &r.copy_mse, &r.difference_error, &r.true_spread}) *sum /= all;
  for (double* sum : {&r.spearman, &r.depth0_spearman, &r.top1, &r.regret}) *sum /= ranked;
  const double judged = std::max(r.return_states, 1);
  for (const auto& field : kReturnFields) r.*field.report /= judged;
}

}  // namespace

double spearman_correlation(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.size() < 2) throw std::invalid_argument("spearman_correlation: two equal samples of 2 or more");
  const auto ra = ranks_of(a), rb = ranks_of(b);
  const double mean = (static_cast<double>(a.size()) - 1) / 2;
  double ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ab += (ra[i] - mean) * (rb[i] - mean);
    aa += (ra[i] - mean) * (ra[i] - mean);
    bb += (rb[i] - mean) * (rb[i] - mean);
  }
  return aa > 0 && bb > 0 ? ab / std::sqrt(aa * bb) : 0;
}

torch::Tensor noise_ladder(const torch::Tensor& candidates, double max_std, at::Generator& g) {
  const auto n = candidates.size(0);
  const auto ladder = torch::linspace(0, max_std, n, candidates.options()).unsqueeze(1);
  return (candidates + ladder * at::randn(candidates.sizes(), g, candidates.options())).clamp(-1, 1);
}

nlohmann::json RankingReport::to_json() const {
  nlohmann::json json = {{"states", states}, {"tied_states", tied_states}, {"spearman", spearman},
                         {"depth0_spearman", depth0_spearman}, {"top1", top1}, {"regret", regret},
                         {"difference_error", difference_error}, {"true_spread", true_spread},
                         {"model_mse", model_mse}, {"copy_mse", copy_mse}, {"return_states", return_states}};
  for (const auto& field : kReturnFields) json[field.name] = this->*field.report;
  return json;
}

RankingReport measure_ranking(Agent& agent, search::WorldModel& model, SimulatorWorldModel& oracle,
                              const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                              const RankingOptions& options) {
  if (options.candidates < 2) throw std::invalid_argument("measure_ranking: at least 2 candidates to rank");
  if (!(options.candidate_noise >= 0 && std::isfinite(options.candidate_noise)))
    throw std::invalid_argument("measure_ranking: candidate noise must be a finite std >= 0");
  if (options.rollouts < 0 || options.rollout_horizon < 1)
    throw std::invalid_argument("measure_ranking: rollouts >= 0 and a rollout horizon >= 1");
  c10::InferenceMode guard;
  auto generator = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  RankingReport report;
  auto env = make_env();
  std::unique_ptr<ReturnEstimator> estimator;
  if (options.rollouts > 0) estimator = std::make_unique<ReturnEstimator>(make_env, obs_keys, options);
  for (int episode = 0; episode < options.episodes; ++episode) {
    auto obs = env->reset(options.seed + static_cast<uint64_t>(episode));
    for (int step = 0;; ++step) {
      const auto state = torch::tensor(observation_vector(obs, obs_keys)).to(agent.device());
      if (step % options.every == 0)
        add(report, measure_state(agent, model, oracle, estimator.get(), state,
                                  torch::tensor(simulator_state(*env), torch::kDouble), options, generator));
      const auto action = to_vector(agent.act(state.unsqueeze(0), ActMode::Eval)[0]);
      auto result = env->step(action);
      if (result.terminated || result.truncated || result.unstable) break;
      obs = std::move(result.obs);
    }
  }
  average(report);
  return report;
}

RankingReport ranking_of_run(const std::string& run_dir, const std::vector<std::string>& overrides,
                             RankingOptions options) {
  auto run = load_run_agent(run_dir, overrides, options.checkpoint);
  const auto& config = run.config;
  const auto make_env = task_env_factory(config);
  if (options.candidates <= 0) options.candidates = static_cast<int>(config.search.params.n);
  options.gamma = config.train.gamma;
  SimulatorWorldModel oracle(make_env(), config.replay.obs_keys);
  std::unique_ptr<search::WorldModel> model;
  if (config.world_model.kind == WorldModelKind::Identity) model = std::make_unique<IdentityWorldModel>();
  else if (config.world_model.kind == WorldModelKind::Simulator)
    model = std::make_unique<SimulatorWorldModel>(make_env(), config.replay.obs_keys);
  else if (config.world_model.path.empty())
    throw std::invalid_argument(fmt::format("run '{}' has no world_model.path: give one (or world_model.kind=identity)", run_dir));
  else
    model = std::make_unique<search::DynamicsWorldModel>(
        load_frozen_world_model(config.world_model.path, run.state_dim, run.action_dim, run.agent->device()));
  return measure_ranking(*run.agent, *model, oracle, make_env, config.replay.obs_keys, options);
}

}  // namespace qwm
