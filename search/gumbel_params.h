#pragma once
// search.gumbel (and ezv2.gumbel): the settings of EfficientZero V2's sampled Gumbel search
// (search/gumbel_search.h), its defaults.
#include <cstdint>

namespace qwm::search {

struct GumbelParams {
  int64_t root_samples = 16;   // m: sampled root actions (the arms of sequential halving)
  int64_t policy_samples = 4;  // of which kept as the policy drew them; the others are widened
  double widen = 3.0;          // the widened arms' spread about the draws' mean, in multiples of theirs
  int64_t inner_samples = 2;   // actions drawn at an inner node when it is first expanded
  int64_t simulations = 32;    // n: the budget per root
  double c_visit = 50;         // sigma(q) = (c_visit + max visits) c_scale q
  double c_scale = 0.1;
  double discount = 0.99;      // of the simulated returns
  bool noise = true;           // Gumbel noise at the root while collecting (EZ-V2 draws none for continuous actions)
  // Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

}  // namespace qwm::search
