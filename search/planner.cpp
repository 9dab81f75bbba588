#include "search/planner.h"

#include <algorithm>
#include <stdexcept>

namespace qwm::search {

// Per root state: N sampler and N critic rows at the root; then at each depth d the world model
// steps the N x (paths per root action) live paths (k_eff rows each), and the sampler and the
// critic see every resulting state with N actions (N_leaf at depth D).
int64_t network_rows(const SearchParams& p, bool deterministic_world_model) {
  const int64_t k_eff = deterministic_world_model && p.collapse_deterministic ? 1 : p.k;
  int64_t rows = 2 * p.n, paths = 1;
  for (int64_t d = 1; d <= p.depth; ++d) {
    rows += p.n * paths * k_eff;
    const int64_t actions = d == p.depth ? p.n_leaf : p.n;
    rows += 2 * p.n * paths * p.k * actions;
    if (d < p.depth) paths = p.beam > 0 ? std::min(p.beam, paths * p.k * p.n) : paths * p.k * p.n;
  }
  return rows;
}

}  // namespace qwm::search
