// Uses one piece of each installed library: a config round trip (qwm_core), a critic ensemble
// (qwm_models) and the search parameters (qwm_search). Prints "downstream ok" on success.
#include <iostream>

#include "models/critic_ensemble.h"
#include "qwm/config.h"
#include "search/tree_params.h"

#include <torch/torch.h>

struct Toy {
  int64_t ensemble = 2;
  void describe(qwm::config::FieldVisitor& v) { v.field("ensemble", ensemble, "critics"); }
};

int main() {
  Toy toy;
  qwm::config::load_yaml_text(qwm::config::describer(toy), "ensemble: 3\n");
  qwm::models::CriticEnsembleOptions options;
  options.state_dim = 4;
  options.action_dim = 2;
  options.ensemble_size = toy.ensemble;
  options.hidden_sizes = {8};
  qwm::models::CriticEnsemble critic(options);
  const auto q = critic->forward(torch::zeros({5, 4}), torch::zeros({5, 2}));
  qwm::search::SearchParams params;
  params.validate();
  if (q.size(0) != 3 || q.size(1) != 5) return 1;
  std::cout << "downstream ok\n";
  return 0;
}
