// qwm.TreeSearch (docs/python.md, "The search over your own models"): the project's batched tree
// search (search/tree_search.h) over Python callables for the sampler, world model and critic.
#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "qwm/config.h"
#include "qwm/run_config.h"  // describe(SearchParams): the same keys as search.* in a config
#include "search/tree_search.h"
#include "tensors.h"

namespace qwm::python {

namespace {

// What a callable returned, as a tensor of `shape` (-1: any size there) in the states' dtype. NaN
// may pass: the search ranks it as its own models' (docs/search.md, "Behaviour on NaN").
torch::Tensor returned(const py::object& value, const std::string& what, const std::vector<int64_t>& shape,
                       const torch::Tensor& like) {
  auto t = checked_values(value, what, {static_cast<int64_t>(shape.size())}, /*finite=*/false);
  for (size_t i = 0; i < shape.size(); ++i)
    if (shape[i] >= 0 && t.size(static_cast<int64_t>(i)) != shape[i])
      throw std::invalid_argument(fmt::format("{} returned shape [{}], expected [{}] (-1: any)", what,
                                              fmt::join(t.sizes(), ", "), fmt::join(shape, ", ")));
  return t.to(like.options()).contiguous();
}

// sampler(states [B, S], n) -> actions [B, n, A]
class PySampler : public search::ActionSampler {
 public:
  explicit PySampler(py::function fn) : fn_(std::move(fn)) {}
  torch::Tensor sample(const search::State& states, int64_t n, at::Generator&) override {
    return returned(fn_(states[0], n), "sampler", {states.batch_size(), n, -1}, states[0]);
  }

 private:
  py::function fn_;
};

// world_model(states [B, S], actions [B, A], k) -> next states [B, k, S]
class PyWorldModel : public search::WorldModel {
 public:
  PyWorldModel(py::function fn, bool deterministic) : fn_(std::move(fn)), deterministic_(deterministic) {}
  search::State step(const search::State& states, const torch::Tensor& actions, int64_t k, at::Generator&) override {
    const auto& s = states[0];
    return search::State(returned(fn_(s, actions, k), "world_model", {s.size(0), k, s.size(1)}, s));
  }
  bool is_deterministic() const override { return deterministic_; }

 private:
  py::function fn_;
  bool deterministic_;
};

// critic(states [B, S], actions [B, A]) -> Q [B]
class PyCritic : public search::Critic {
 public:
  explicit PyCritic(py::function fn) : fn_(std::move(fn)) {}
  torch::Tensor q(const search::State& states, const torch::Tensor& actions) override {
    return returned(fn_(states[0], actions), "critic", {states.batch_size()}, states[0]);
  }

 private:
  py::function fn_;
};

// Keyword arguments as search.* config overrides ("depth=2"), read by the config's own parser.
search::SearchParams params_of(const py::kwargs& kwargs) {
  std::vector<std::string> overrides;
  for (const auto& [key, value] : kwargs) {
    const auto text = py::isinstance<py::bool_>(value) ? std::string(value.cast<bool>() ? "true" : "false")
                                                       : py::str(value).cast<std::string>();
    overrides.push_back(fmt::format("{}={}", py::str(key).cast<std::string>(), text));
  }
  search::SearchParams params;
  config::load_yaml_text([&params](config::FieldVisitor& v) { describe(v, params); }, "", overrides);
  return params;
}

class PyTreeSearch {
 public:
  PyTreeSearch(py::function sampler, py::function world_model, py::function critic, bool deterministic, uint64_t seed,
               const py::kwargs& params)
      : sampler_(std::move(sampler)), world_model_(std::move(world_model), deterministic), critic_(std::move(critic)),
        search_(params_of(params), {&sampler_, &world_model_, &critic_, nullptr}),
        generator_(at::make_generator<at::CPUGeneratorImpl>(seed)) {}

  // One decision per root state: states [B, S] (or [S]).
  py::dict search(py::handle states) {
    auto root = checked_values(states, "states", {1, 2}).to(torch::kFloat32);
    if (root.dim() == 1) root = root.unsqueeze(0);
    const auto result = search_.search(search::State(root.contiguous()), generator_);
    py::dict out;
    out["action"] = result.action;
    out["index"] = result.index;
    out["candidates"] = result.candidates;
    out["scores"] = result.scores;
    out["q"] = result.q;
    out["all_nan"] = result.all_nan;
    return out;
  }
  const search::SearchParams& params() const { return search_.params(); }

 private:
  PySampler sampler_;
  PyWorldModel world_model_;
  PyCritic critic_;
  search::TreeSearch search_;
  at::Generator generator_;
};

}  // namespace

void bind_search(py::module_& m) {
  py::class_<PyTreeSearch>(m, "TreeSearch", "the tree search of docs/search.md over Python callables")
      .def(py::init<py::function, py::function, py::function, bool, uint64_t, const py::kwargs&>(), py::arg("sampler"),
           py::arg("world_model"), py::arg("critic"), py::kw_only(), py::arg("deterministic") = false,
           py::arg("seed") = 0, "keyword arguments: the search.* keys of a config (n, k, depth, beam, ...)")
      .def("search", &PyTreeSearch::search, py::arg("states"),
           "dict: action [B, A], index [B], candidates [B, N, A], scores [B, N], q [B, N], all_nan [B]")
      .def_property_readonly("depth", [](const PyTreeSearch& s) { return s.params().depth; })
      .def_property_readonly("n", [](const PyTreeSearch& s) { return s.params().n; });
}

}  // namespace qwm::python
