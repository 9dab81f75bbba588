#include "search/planner.h"

#include <stdexcept>

namespace qwm::search {

PlannerKind parse_planner_kind(const std::string& text) {
  if (text == "tree") return PlannerKind::Tree;
  if (text == "mppi") return PlannerKind::Mppi;
  if (text == "gumbel") return PlannerKind::Gumbel;
  throw std::invalid_argument("planner '" + text + "': expected tree, mppi or gumbel");
}

std::string to_string(PlannerKind kind) {
  switch (kind) {
    case PlannerKind::Tree: return "tree";
    case PlannerKind::Mppi: return "mppi";
    case PlannerKind::Gumbel: return "gumbel";
  }
  return "tree";
}

void SearchModels::check() const {
  if (sampler == nullptr) throw std::invalid_argument("search: no action sampler given");
  if (world_model == nullptr) throw std::invalid_argument("search: no world model given");
  if (critic == nullptr) throw std::invalid_argument("search: no critic given");
}

}  // namespace qwm::search
