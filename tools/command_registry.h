#pragma once
// Subcommands of the `qwm` program register themselves from their own .cpp file:
//
//   static qwm::cli::Command bench_update("bench update", "time one critic-ensemble TD update",
//       [](CLI::App& cmd) { ...add options...; cmd.callback([] { ... }); });
//
// Parents of a nested path ("bench") are created on demand. Errors thrown from a callback reach
// main(), which prints them as one line on stderr and exits non-zero.
#include <CLI/CLI.hpp>

#include <functional>
#include <string>

namespace qwm::cli {

using CommandSetup = std::function<void(CLI::App& command)>;

struct Command {
  Command(std::string path, std::string description, CommandSetup setup);
};

// Adds every registered command to `app`, in path order.
void install_commands(CLI::App& app);

}  // namespace qwm::cli
