#pragma once
// Several processes' work as threads of one test (docs/distributed.md): `world_size` ranks meet at
// a fresh loopback port below the ephemeral range, and each runs body(group). Returns each rank's
// error message ("" when its body returned).
#include <chrono>
#include <exception>
#include <functional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "qwm/distributed.h"

namespace qwm {

inline std::vector<std::string> on_ranks(int world_size, const std::function<void(ProcessGroup&)>& body) {
  static std::mt19937 ports(std::random_device{}());
  const int port = 20000 + static_cast<int>(ports() % 10000);
  std::vector<std::string> errors(static_cast<size_t>(world_size));
  std::vector<std::thread> threads;
  for (int rank = 0; rank < world_size; ++rank) {
    threads.emplace_back([&, rank] {
      try {
        DistributedEnv env;
        env.rank = rank;
        env.world_size = world_size;
        env.master_port = port;
        env.timeout = std::chrono::seconds(60);
        ProcessGroup group(env);
        body(group);
      } catch (const std::exception& e) {
        errors[static_cast<size_t>(rank)] = e.what();
      }
    });
  }
  for (auto& t : threads) t.join();
  return errors;
}

}  // namespace qwm
