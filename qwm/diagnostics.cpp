#include "qwm/diagnostics.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "models/atomic_file.h"
#include "qwm/learning_curves.h"
#include "qwm/qwm_policy.h"
#include "qwm/trainer.h"
#include "search/adapters.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

std::vector<double> row_values(const torch::Tensor& row) {
  const auto c = row.to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

// The steps of one running episode, kept until it ends.
struct Trace {
  std::vector<std::vector<float>> states;
  std::vector<std::vector<double>> actions;
  std::vector<double> rewards;
  std::vector<size_t> decisions;  // indices into report.decisions, one per step
};

// Adds the d-step open-loop errors (d = 1..depth) of `world_model` along one executed trajectory.
void add_world_model_error(DiagnoseReport& report, search::WorldModel& world_model, const Trace& trace,
                           const std::vector<float>& final_state, int depth, at::Generator& generator) {
  auto rows = trace.states;
  rows.push_back(final_state);
  const auto states = stack_rows(rows);  // [T + 1, S]
  std::vector<std::vector<float>> action_rows;
  for (const auto& a : trace.actions) action_rows.emplace_back(a.begin(), a.end());
  const auto actions = stack_rows(action_rows);  // [T, A]
  const int64_t steps = actions.size(0);
  c10::InferenceMode guard;
  for (int d = 1; d <= depth && d <= steps; ++d) {
    const int64_t count = steps - d + 1;  // start states s_0 .. s_{T-d}
    auto predicted = states.narrow(0, 0, count);
    for (int j = 0; j < d; ++j)
      predicted = world_model.step(search::State(predicted), actions.narrow(0, j, count), 1, generator)[0].select(1, 0);
    const auto target = states.narrow(0, d, count);
    report.wm_mse[d - 1] += (predicted - target).square().mean(1).sum().item<double>();
    if (d == 1) {
      const auto by_dim = (predicted - target).square().sum(0).to(torch::kFloat64).contiguous();
      const auto copy_by_dim = (states.narrow(0, 0, count) - target).square().sum(0).to(torch::kFloat64).contiguous();
      if (report.wm_mse_by_dim.empty()) report.wm_mse_by_dim.assign(by_dim.numel(), 0.0), report.copy_mse_by_dim.assign(by_dim.numel(), 0.0);
      for (int64_t i = 0; i < by_dim.numel(); ++i) {
        report.wm_mse_by_dim[i] += by_dim.data_ptr<double>()[i];
        report.copy_mse_by_dim[i] += copy_by_dim.data_ptr<double>()[i];
      }
    }
    report.copy_mse[d - 1] += (states.narrow(0, 0, count) - target).square().mean(1).sum().item<double>();
    report.wm_pairs[d - 1] += count;
  }
}

double mean_of(const std::vector<double>& values) {
  if (values.empty()) return 0.0;
  double sum = 0;
  for (double v : values) sum += v;
  return sum / static_cast<double>(values.size());
}

}  // namespace

DiagnoseReport diagnose(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                        search::WorldModel* world_model, const DiagnoseOptions& options) {
  DiagnoseReport report;
  report.search_active = policy.search_active(ActMode::Eval);
  Agent& agent = policy.agent();
  const int depth = options.wm_depth > 0 ? options.wm_depth
                                         : static_cast<int>(std::max<int64_t>(1, policy.search_params().depth));
  if (world_model != nullptr) report.wm_mse.assign(depth, 0.0), report.copy_mse.assign(depth, 0.0), report.wm_pairs.assign(depth, 0);
  at::Generator model_generator = at::detail::createCPUGenerator(options.eval.seed);
  std::map<int, Trace> traces;

  auto act = [&](const torch::Tensor& states, const torch::Tensor& simulator_states, const std::vector<int>& episodes) {
    const auto decision = policy.decide(states, ActMode::Eval, /*with_policy_action=*/true,
                                        {episodes.begin(), episodes.end()}, simulator_states);
    const auto at_policy = agent.q_estimate(states, decision.policy_action);
    const auto at_chosen = agent.q_estimate(states, decision.action);
    search::Critic::Estimate at_candidates;
    if (decision.search) {
      const auto& candidates = decision.search->candidates;  // [M, N, A]
      at_candidates = agent.q_estimate(states.repeat_interleave(candidates.size(1), 0), candidates.flatten(0, 1));
    }
    for (size_t i = 0; i < episodes.size(); ++i) {
      const auto row = static_cast<int64_t>(i);
      DecisionRecord record;
      record.episode = episodes[i];
      record.step = static_cast<int>(traces[episodes[i]].actions.size());
      record.policy_action = row_values(decision.policy_action[row]);
      record.action = row_values(decision.action[row]);
      record.q_policy = at_policy.q[row].item<double>();
      record.q_policy_std = at_policy.spread[row].item<double>();
      record.q_chosen = at_chosen.q[row].item<double>();
      record.q_chosen_std = at_chosen.spread[row].item<double>();
      record.overrode = !torch::equal(decision.action[row], decision.policy_action[row].to(decision.action.options()));
      if (decision.search) {
        const auto& r = *decision.search;
        const int64_t n = r.candidates.size(1);
        for (int64_t c = 0; c < n; ++c) record.candidates.push_back(row_values(r.candidates[row][c]));
        record.q_mean = row_values(at_candidates.q.narrow(0, row * n, n));
        record.q_std = row_values(at_candidates.spread.narrow(0, row * n, n));
        record.scores = row_values(r.scores[row]);
        record.chosen = static_cast<int>(r.index[row].item<int64_t>());
      }
      traces[episodes[i]].decisions.push_back(report.decisions.size());
      report.decisions.push_back(std::move(record));
    }
    return decision.action;
  };

  auto observe = [&](const EpisodeStep& step) {
    Trace& trace = traces[step.episode];
    trace.states.push_back(step.state);
    trace.actions.push_back(step.action);
    trace.rewards.push_back(step.result.reward);
    if (!step.done) return;
    double g = 0;  // the realised discounted return, backwards from the last step
    for (size_t t = trace.rewards.size(); t-- > 0;) {
      g = trace.rewards[t] + options.gamma * g;
      auto& record = report.decisions[trace.decisions[t]];
      record.realised_return = g;
      record.episode_success = step.result.success;
    }
    if (world_model != nullptr)
      add_world_model_error(report, *world_model, trace, observation_vector(step.result.obs, obs_keys), depth,
                            model_generator);
    traces.erase(step.episode);
  };

  auto& generator = agent.generator();
  const auto saved_state = generator.get_state();
  generator.set_current_seed(options.eval.seed);  // the same stream as evaluate(): the same episodes
  try {
    report.eval = policy.needs_simulator_states()
                      ? run_episodes_with_simulator_states(make_env, obs_keys, options.eval, act, observe)
                      : run_episodes(make_env, obs_keys, options.eval,
                                     [&](const torch::Tensor& states, const std::vector<int>& episodes) {
                                       return act(states, torch::Tensor(), episodes);
                                     },
                                     observe);
  } catch (...) {
    generator.set_state(saved_state);
    throw;
  }
  generator.set_state(saved_state);
  for (size_t d = 0; d < report.wm_pairs.size(); ++d)
    if (report.wm_pairs[d] > 0) report.wm_mse[d] /= report.wm_pairs[d], report.copy_mse[d] /= report.wm_pairs[d];
  for (size_t i = 0; i < report.wm_mse_by_dim.size(); ++i)
    report.wm_mse_by_dim[i] /= report.wm_pairs[0], report.copy_mse_by_dim[i] /= report.wm_pairs[0];
  return report;
}

nlohmann::json DiagnoseReport::summary(const DiagnoseOptions& options) const {
  nlohmann::json out;
  out["episodes"] = eval.episodes;
  out["successes"] = eval.successes;
  out["success_rate"] = eval.success_rate;
  out["wilson"] = {eval.wilson_low, eval.wilson_high};
  out["mean_length"] = eval.mean_length;
  out["search_active"] = search_active;
  std::vector<double> over_gap, kept_gap, over_std, kept_std, margins;
  for (const auto& d : decisions) {
    (d.overrode ? over_gap : kept_gap).push_back(d.q_chosen - d.realised_return);
    (d.overrode ? over_std : kept_std).push_back(d.q_chosen_std);
    if (d.overrode) margins.push_back(d.q_chosen - d.q_policy);
  }
  out["decisions"] = decisions.size();
  out["overrides"] = over_gap.size();
  out["override_rate"] = decisions.empty() ? 0.0 : static_cast<double>(over_gap.size()) / decisions.size();
  // The critic's overrating of what was executed: Q(s, a) minus the realised return.
  out["overestimation"] = {{"overrides", mean_of(over_gap)}, {"kept", mean_of(kept_gap)},
                           {"gap", mean_of(over_gap) - mean_of(kept_gap)}};
  out["q_std_executed"] = {{"overrides", mean_of(over_std)}, {"kept", mean_of(kept_std)}};
  out["q_margin_overrides"] = {{"mean", mean_of(margins)},
                               {"min", margins.empty() ? 0.0 : *std::min_element(margins.begin(), margins.end())},
                               {"max", margins.empty() ? 0.0 : *std::max_element(margins.begin(), margins.end())}};
  // Realised return and predicted Q of the overrides, in 8 equal-width bins of their Q margin.
  nlohmann::json bins = nlohmann::json::array();
  if (!margins.empty()) {
    const double low = *std::min_element(margins.begin(), margins.end());
    const double high = *std::max_element(margins.begin(), margins.end());
    const int count = 8;
    const double width = std::max(high - low, 1e-9) / count;
    std::vector<std::vector<double>> realised(count), predicted(count);
    for (const auto& d : decisions) {
      if (!d.overrode) continue;
      const int b = std::min(count - 1, static_cast<int>((d.q_chosen - d.q_policy - low) / width));
      realised[b].push_back(d.realised_return);
      predicted[b].push_back(d.q_chosen);
    }
    for (int b = 0; b < count; ++b)
      if (!realised[b].empty())
        bins.push_back({{"low", low + b * width}, {"high", low + (b + 1) * width}, {"decisions", realised[b].size()},
                        {"realised_return", mean_of(realised[b])}, {"q_executed", mean_of(predicted[b])}});
  }
  out["margin_bins"] = bins;
  // Episode success against how often the search overrode the policy in it.
  std::map<int, std::pair<int, int>> per_episode;  // episode -> (overrides, decisions)
  for (const auto& d : decisions) {
    auto& [overrides, count] = per_episode[d.episode];
    overrides += d.overrode ? 1 : 0;
    ++count;
  }
  nlohmann::json episodes = nlohmann::json::array();
  for (const auto& [episode, counts] : per_episode)
    episodes.push_back({{"episode", episode}, {"success", eval.episode_success.at(episode) != 0},
                        {"override_fraction", static_cast<double>(counts.first) / counts.second}});
  out["per_episode"] = episodes;
  if (!wm_pairs.empty()) {
    nlohmann::json wm;
    for (size_t d = 0; d < wm_pairs.size(); ++d)
      wm.push_back({{"depth", d + 1}, {"mse", wm_mse[d]}, {"copy_mse", copy_mse[d]}, {"pairs", wm_pairs[d]}});
    out["world_model"] = wm;
    out["world_model_depth1_by_dim"] = {{"mse", wm_mse_by_dim}, {"copy_mse", copy_mse_by_dim}};
  }
  nlohmann::json flags = nlohmann::json::array();
  const double gap = mean_of(over_gap) - mean_of(kept_gap);
  // Both flags compare overrides with the policy's own actions, so both groups need decisions
  // (without search.anchor every decision is an override and there is nothing to compare with).
  const bool comparable = static_cast<int>(over_gap.size()) >= options.min_overrides &&
                          static_cast<int>(kept_gap.size()) >= options.min_overrides;
  if (comparable && gap > options.flag_gap)
    flags.push_back(fmt::format("overrated overrides: the critic overrates the actions the search chose over the "
                                "policy by {:.3f} more than the policy's own ({:.3f} vs {:.3f}, {} overrides)",
                                gap, mean_of(over_gap), mean_of(kept_gap), over_gap.size()));
  if (comparable && mean_of(over_std) > 2 * mean_of(kept_std) && mean_of(over_std) > 0)
    flags.push_back(fmt::format("uncertain overrides: the ensemble disagrees {:.1f}x more on the overrides than on "
                                "the policy's own actions", mean_of(over_std) / std::max(mean_of(kept_std), 1e-12)));
  for (size_t d = 0; d < wm_pairs.size(); ++d)
    if (wm_pairs[d] > 0 && wm_mse[d] >= copy_mse[d])
      flags.push_back(fmt::format("world model no better than copying the state at depth {} (mse {:.3g} vs {:.3g})",
                                  d + 1, wm_mse[d], copy_mse[d]));
  out["flags"] = flags;
  return out;
}

DiagnoseReport diagnose_run(const std::string& run_dir, const std::string& search,
                            const std::vector<std::string>& overrides, DiagnoseOptions& options) {
  auto run = load_run_agent(run_dir, overrides, options.checkpoint);
  RunConfig& config = run.config;
  if (search.empty()) throw std::invalid_argument("diagnose: say --search on or off");
  apply_search_switch(config, search);
  options.gamma = config.train.gamma;
  auto policy = make_policy(config, *run.agent, run.state_dim, run.action_dim);
  std::unique_ptr<search::DynamicsWorldModel> world_model;
  if (!config.world_model.path.empty())
    world_model = std::make_unique<search::DynamicsWorldModel>(
        load_frozen_world_model(config.world_model.path, run.state_dim, run.action_dim, run.agent->device()));
  return diagnose(*policy, task_env_factory(config), config.replay.obs_keys, world_model.get(), options);
}

void write_diagnosis(const DiagnoseReport& report, const DiagnoseOptions& options, const std::string& dir) {
  fs::create_directories(dir);
  auto write_atomically = [&](const std::string& name, const std::function<void(std::ostream&)>& write) {
    std::ostringstream text;
    write(text);
    write_file_atomically((fs::path(dir) / name).string(), text.str());
  };
  const auto summary = report.summary(options);
  write_atomically("summary.json", [&](std::ostream& out) { out << summary.dump(2) << "\n"; });
  write_atomically("decisions.jsonl", [&](std::ostream& out) {
    for (const auto& d : report.decisions)
      out << nlohmann::json{{"episode", d.episode}, {"step", d.step}, {"policy_action", d.policy_action},
                            {"action", d.action}, {"candidates", d.candidates}, {"q_mean", d.q_mean},
                            {"q_std", d.q_std}, {"scores", d.scores}, {"chosen", d.chosen},
                            {"overrode", d.overrode}, {"q_policy", d.q_policy}, {"q_policy_std", d.q_policy_std},
                            {"q_chosen", d.q_chosen}, {"q_chosen_std", d.q_chosen_std},
                            {"realised_return", d.realised_return}, {"episode_success", d.episode_success}}
                 .dump()
          << "\n";
  });
  // The picture: realised return and predicted Q of the overrides against their Q margin.
  GroupCurve realised, predicted;
  realised.label = "realised return";
  predicted.label = "critic's Q (executed)";
  for (const auto& bin : summary["margin_bins"]) {
    const double x = (bin["low"].get<double>() + bin["high"].get<double>()) / 2;
    for (auto* curve : {&realised, &predicted}) {
      const double y = curve == &realised ? bin["realised_return"].get<double>() : bin["q_executed"].get<double>();
      curve->steps.push_back(x);
      curve->mean.push_back(y);
      curve->low.push_back(y);
      curve->high.push_back(y);
    }
  }
  if (!realised.steps.empty()) {
    PlotOptions plot;
    plot.title = fmt::format("overrides: {} of {} decisions; success {:.2f}", summary["overrides"].get<size_t>(),
                             report.decisions.size(), report.eval.success_rate);
    plot.x_label = "Q margin of the override (Q executed - Q policy)";
    plot.y_label = "value";
    plot.unit_range = false;
    plot.x_from_zero = false;
    plot.legend_stats = false;
    write_curves_png({realised, predicted}, plot, (fs::path(dir) / "margin.png").string());
  }
}

}  // namespace qwm
