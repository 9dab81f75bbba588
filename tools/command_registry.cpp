#include "tools/command_registry.h"

#include <algorithm>
#include <map>
#include <sstream>
#include <vector>

namespace qwm::cli {
namespace {

struct Entry {
  std::string path;
  std::string description;
  CommandSetup setup;
};

std::vector<Entry>& registry() {
  static std::vector<Entry> entries;  // function-local: safe from static-init order
  return entries;
}

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> parts;
  std::istringstream in(path);
  for (std::string word; in >> word;) parts.push_back(word);
  return parts;
}

}  // namespace

Command::Command(std::string path, std::string description, CommandSetup setup) {
  registry().push_back({std::move(path), std::move(description), std::move(setup)});
}

void install_commands(CLI::App& app) {
  auto entries = registry();
  std::sort(entries.begin(), entries.end(),
            [](const Entry& a, const Entry& b) { return a.path < b.path; });
  std::map<std::string, CLI::App*> groups;  // "bench" -> its CLI::App
  for (const auto& entry : entries) {
    const auto parts = split_path(entry.path);
    CLI::App* parent = &app;
    std::string prefix;
    for (size_t i = 0; i + 1 < parts.size(); ++i) {
      prefix += (prefix.empty() ? "" : " ") + parts[i];
      auto found = groups.find(prefix);
      if (found == groups.end()) {
        CLI::App* group = parent->add_subcommand(parts[i], "commands under '" + prefix + "'");
        group->require_subcommand(1);
        found = groups.emplace(prefix, group).first;
      }
      parent = found->second;
    }
    CLI::App* command = parent->add_subcommand(parts.back(), entry.description);
    entry.setup(*command);
  }
}

}  // namespace qwm::cli
