#pragma once
// The seed schedule: every seed a run derives from its `seed` is seed_of(run seed, stream, index),
// so a run depends only on its config, never on timing (docs/training.md "The training loop",
// docs/distributed.md). The formulas below are the ones runs have always used: changing one
// changes the numbers of every run (tests/qwm/test_seed_schedule.cpp pins them).
#include <cstdint>

namespace qwm {

// What a seed is for; `rank` is the process's (docs/distributed.md; 0 in a run of one process).
struct SeedStream {
  // The seed of run seed s, index i and rank r (uint64 arithmetic, modulo 2^64):
  enum class Kind {
    Episodes,      // the i-th training episode's env reset:          s x 1000003 + r x 10^9 + i
    Agent,         // the agent's own generator (acting, search):     s x 7919 + 17
    ActingAgent,   // train.overlap's acting copy of the agent:       s x 7919 + 1000003
    Actor,         // an actor's generator restarted at env step i:   s x 7919 + r x 1000003 + i x 1000000007
    VideoBatches,  // train-vwm's batch draws restarted after step i: s x 1000003 + r x 1000000007 + i
  };
  Kind kind = Kind::Agent;
  int rank = 0;

  static SeedStream episodes(int rank = 0) { return {Kind::Episodes, rank}; }
  static SeedStream agent() { return {Kind::Agent, 0}; }
  static SeedStream acting_agent() { return {Kind::ActingAgent, 0}; }
  static SeedStream actor(int rank) { return {Kind::Actor, rank}; }
  static SeedStream video_batches(int rank) { return {Kind::VideoBatches, rank}; }
};

// The seed of draw `index` of `stream` in the run seeded `run_seed` (the table above).
uint64_t seed_of(uint64_t run_seed, SeedStream stream, uint64_t index = 0);

}  // namespace qwm
