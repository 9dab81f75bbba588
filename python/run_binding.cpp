// qwm.load_run and qwm.Run (docs/python.md, "Runs"): a run folder's agent and the policy
// `qwm eval` builds over it (load_run_agent, make_policy: qwm/trainer.h, qwm/qwm_policy.h), so
// that a Python loop acts as the evaluation does, with the search or without it.
#include <fmt/format.h>
#include <pybind11/stl.h>
#include <yaml-cpp/yaml.h>

#include <charconv>
#include <map>
#include <optional>

#include "bindings.h"
#include "qwm/qwm_policy.h"
#include "qwm/trainer.h"
#include "qwm/world_model_bounds.h"
#include "tensors.h"

namespace qwm::python {

namespace {

// A plain YAML scalar as Python reads the config: int, float, bool, None, else str.
py::object scalar_of(const YAML::Node& node) {
  const std::string text = node.Scalar();
  if (node.Tag() == "!") return py::str(text);  // quoted
  int64_t integer = 0;
  const auto end = text.data() + text.size();
  if (!text.empty() && std::from_chars(text.data(), end, integer).ptr == end) return py::int_(integer);
  char* parsed = nullptr;
  const double real = std::strtod(text.c_str(), &parsed);
  if (!text.empty() && parsed == text.c_str() + text.size()) return py::float_(real);
  if (text == "true" || text == "false") return py::bool_(text == "true");
  if (text.empty() || text == "null" || text == "~") return py::none();
  return py::str(text);
}

py::object python_of(const YAML::Node& node) {
  if (node.IsMap()) {
    py::dict out;
    for (const auto& entry : node) out[py::str(entry.first.Scalar())] = python_of(entry.second);
    return out;
  }
  if (node.IsSequence()) {
    py::list out;
    for (const auto& item : node) out.append(python_of(item));
    return out;
  }
  return node.IsScalar() ? scalar_of(node) : py::none();
}

class PyRun {
 public:
  PyRun(const std::string& path, const std::vector<std::string>& overrides) : run_(load_run_agent(path, overrides)) {}

  // As evaluate() begins an evaluation (qwm/evaluator.cpp): the agent's generator seeded, no plans kept.
  void reset(uint64_t seed) {
    run_.agent->generator().set_current_seed(seed);
    for (auto& [switch_name, policy] : policies_) policy->reset_planner();
  }

  // One decision in ActMode::Eval (`qwm eval`'s): obs a dict as Env.reset / step return it, or the
  // state [S] / [B, S]; search None = the run's search.at, True / False = --search on / off.
  torch::Tensor act(py::handle obs, std::optional<bool> search, std::optional<int64_t> episode, const PyEnv* env) {
    auto [states, batched] = states_of(obs);
    auto& chosen = policy(search);
    const auto simulator_states = simulator_states_of(chosen, states, env);
    std::vector<int64_t> episodes;
    if (episode) episodes.assign(static_cast<size_t>(states.size(0)), *episode);
    torch::Tensor action;
    {
      py::gil_scoped_release release;
      action = chosen.act(states, ActMode::Eval, episodes, simulator_states).to(torch::kCPU);
    }
    return batched ? action : action[0];
  }

  // The search's own ingredients (Agent::search_sampler, search_critic), on the agent's generator.
  torch::Tensor sample(py::handle states, int64_t n) {
    c10::InferenceMode guard;
    const auto s = states_of(states).first.to(run_.agent->device());
    return run_.agent->search_sampler().sample(search::State(s), n, run_.agent->generator());
  }
  torch::Tensor critic(py::handle states, py::handle actions) {
    c10::InferenceMode guard;
    const auto [s, a] = rows_of(states, actions);
    return run_.agent->search_critic().q(search::State(s), a);
  }

  // The world model the search steps (world_model.kind learned or identity): next states [B, k, S].
  torch::Tensor world_model(py::handle states, py::handle actions, int64_t k) {
    const auto& config = run_.config;
    if (config.world_model.kind == WorldModelKind::Simulator)
      throw std::invalid_argument("world_model.kind=simulator: its states are the env's own; step the Env instead");
    if (config.world_model.kind == WorldModelKind::Learned && config.world_model.path.empty())
      throw std::invalid_argument("this run has no world model: set world_model.path (a `qwm train-wm` checkpoint) or world_model.kind=identity");
    if (k < 1) throw std::invalid_argument(fmt::format("world_model: k must be >= 1, got {}", k));
    auto& model = policy(true).world_model();
    c10::InferenceMode guard;
    const auto [s, a] = rows_of(states, actions);
    return model.step(search::State(s), a, k, run_.agent->generator())[0];
  }

  py::object config() const {
    RunConfig copy = run_.config;
    return python_of(YAML::Load(dump_run_config(copy)));
  }
  const RunConfig& run_config() const { return run_.config; }
  int64_t state_dim() const { return run_.state_dim; }
  int64_t action_dim() const { return run_.action_dim; }

 private:
  // The states [B, S] float32 of `obs`, and whether it came batched.
  std::pair<torch::Tensor, bool> states_of(py::handle obs) const {
    torch::Tensor states;
    if (py::isinstance<py::dict>(obs)) {
      const auto row = observation_vector(observation_of(obs.cast<py::dict>()), run_.config.replay.obs_keys);
      states = torch::tensor(row, torch::kFloat32).unsqueeze(0);
    } else {
      states = checked_values(obs, "obs", {1, 2}).to(torch::kFloat32);
    }
    const bool batched = states.dim() == 2 && !py::isinstance<py::dict>(obs);
    if (states.dim() == 1) states = states.unsqueeze(0);
    if (states.size(1) != run_.state_dim)
      throw std::invalid_argument(fmt::format("obs: this run's policy takes {} values a row (replay.obs_keys: {}), got {}",
                                              run_.state_dim, fmt::join(run_.config.replay.obs_keys, ", "), states.size(1)));
    return {states.contiguous(), batched};
  }

  // States [B, S] and actions [B, A] of one batch, on the agent's device.
  std::pair<torch::Tensor, torch::Tensor> rows_of(py::handle states, py::handle actions) const {
    const auto s = states_of(states).first.to(run_.agent->device());
    auto a = checked_values(actions, "actions", {1, 2}).to(s.options());
    if (a.dim() == 1) a = a.unsqueeze(0);
    if (a.size(0) != s.size(0) || a.size(1) != run_.action_dim)
      throw std::invalid_argument(fmt::format("actions: expected [{}, {}] for {} state(s), got [{}]", s.size(0),
                                              run_.action_dim, s.size(0), fmt::join(a.sizes(), ", ")));
    return {s, a.contiguous()};
  }

  // world_model.kind = simulator searches the env's own physics from its current state.
  torch::Tensor simulator_states_of(const QwmPolicy& chosen, const torch::Tensor& states, const PyEnv* env) const {
    if (!chosen.needs_simulator_states()) return {};
    if (env == nullptr || states.size(0) != 1)
      throw std::invalid_argument("world_model.kind=simulator searches the env's own physics: pass one observation and env= (the Env it came from)");
    return simulator_states({&env->env()});
  }

  // The policy `qwm eval --search on|off` builds, made on first use (with the search on, a run
  // without its world model fails here, with make_policy's message).
  QwmPolicy& policy(std::optional<bool> search) {
    const std::string switch_name = search ? (*search ? "on" : "off") : "";
    auto& slot = policies_[switch_name];
    if (!slot) {
      RunConfig config = run_.config;
      apply_search_switch(config, switch_name);
      slot = make_policy(config, *run_.agent, run_.state_dim, run_.action_dim);
    }
    return *slot;
  }

  LoadedRun run_;
  std::map<std::string, std::unique_ptr<QwmPolicy>> policies_;  // by search switch: "", "on", "off"
};

}  // namespace

void bind_runs(py::module_& m) {
  m.def("load_run", [](const std::string& path, const std::vector<std::string>& overrides) { return PyRun(path, overrides); },
        py::arg("path"), py::arg("overrides") = std::vector<std::string>{},
        "a run folder's agent from its latest checkpoint (config.yaml plus key=value overrides)");
  py::class_<PyRun>(m, "Run", "a trained run and the policy qwm eval builds over it")
      .def_property_readonly("task", [](const PyRun& r) { return r.run_config().task; })
      .def_property_readonly("state_dim", &PyRun::state_dim)
      .def_property_readonly("action_dim", &PyRun::action_dim)
      .def_property_readonly("obs_keys", [](const PyRun& r) { return r.run_config().replay.obs_keys; })
      .def_property_readonly("config", &PyRun::config, "the resolved config as a dict")
      .def("make_env", [](const PyRun& r) { return PyEnv(task_env_factory(r.run_config())()); },
           "the env `qwm eval` evaluates this run on (its task, train.horizon and reward)")
      .def("reset", &PyRun::reset, py::arg("seed"), "start an evaluation as qwm eval --seed does")
      .def("sample", &PyRun::sample, py::arg("states"), py::arg("n"), "the search's proposals: [B, n, A]")
      .def("critic", &PyRun::critic, py::arg("states"), py::arg("actions"),
           "Q [B] as the search scores it (search.critic's reduction of the ensemble)")
      .def("world_model", &PyRun::world_model, py::arg("states"), py::arg("actions"), py::arg("k") = 1,
           "the search's world model: next states [B, k, S]")
      .def("act", &PyRun::act, py::arg("obs"), py::arg("search") = py::none(), py::arg("episode") = py::none(),
           py::arg("env") = nullptr, "actions [A] (or [B, A] for states [B, S]), float32");
}

}  // namespace qwm::python
