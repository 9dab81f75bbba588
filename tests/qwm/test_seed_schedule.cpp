// The seed schedule (qwm/seed_schedule.h) gives the seeds runs have always used: each stream
// against the formula it replaced, written out, for a few run seeds, ranks and indices.
#include <gtest/gtest.h>

#include <cstdint>
#include <set>

#include "qwm/seed_schedule.h"

namespace qwm {
namespace {

TEST(SeedSchedule, EveryStreamIsTheFormulaRunsHaveAlwaysUsed) {
  for (const uint64_t s : {0ULL, 1ULL, 7ULL, 123456789ULL}) {
    for (const int r : {0, 1, 3}) {
      for (const uint64_t i : {0ULL, 1ULL, 5000ULL}) {
        const auto u = static_cast<uint64_t>(r);
        EXPECT_EQ(seed_of(s, SeedStream::episodes(r), i), s * 1'000'003ULL + 1'000'000'000ULL * u + i);
        EXPECT_EQ(seed_of(s, SeedStream::actor(r), i), s * 7919ULL + 1'000'003ULL * u + 1'000'000'007ULL * i);
        EXPECT_EQ(seed_of(s, SeedStream::video_batches(r), i), s * 1000003 + u * 1000000007ull + i);
      }
    }
    EXPECT_EQ(seed_of(s, SeedStream::agent()), s * 7919 + 17);
    EXPECT_EQ(seed_of(s, SeedStream::acting_agent()), s * 7919 + 1'000'003);
  }
  // A single process's episodes are rank 0's: seed * 1000003 + e (docs/training.md).
  EXPECT_EQ(seed_of(2, SeedStream::episodes(), 4), 2'000'010ULL);
}

TEST(SeedSchedule, ARunsGeneratorsStartApart) {
  const uint64_t s = 3;
  const std::set<uint64_t> seeds{seed_of(s, SeedStream::agent()), seed_of(s, SeedStream::acting_agent()),
                                 seed_of(s, SeedStream::actor(2)), seed_of(s, SeedStream::episodes())};
  EXPECT_EQ(seeds.size(), 4u);
}

}  // namespace
}  // namespace qwm
