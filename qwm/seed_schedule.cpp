#include "qwm/seed_schedule.h"

#include <stdexcept>

namespace qwm {

// The table of qwm/seed_schedule.h, in uint64 arithmetic as the runs always computed it.
uint64_t seed_of(uint64_t run_seed, SeedStream stream, uint64_t index) {
  const auto rank = static_cast<uint64_t>(stream.rank);
  switch (stream.kind) {
    case SeedStream::Kind::Episodes: return run_seed * 1'000'003ULL + 1'000'000'000ULL * rank + index;
    case SeedStream::Kind::Agent: return run_seed * 7919ULL + 17ULL;
    case SeedStream::Kind::ActingAgent: return run_seed * 7919ULL + 1'000'003ULL;
    case SeedStream::Kind::Actor: return run_seed * 7919ULL + 1'000'003ULL * rank + 1'000'000'007ULL * index;
    case SeedStream::Kind::VideoBatches: return run_seed * 1'000'003ULL + 1'000'000'007ULL * rank + index;
  }
  throw std::logic_error("seed_of: invalid SeedStream kind");
}

}  // namespace qwm
