// `qwm config show|keys|reference|agents|tasks`: the resolved run config, its keys, the markdown
// reference, and the agent and task registries (qwm/agent_registry.h, envs/task_registry.h).
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <iostream>
#include <string>
#include <vector>

#include "envs/task_registry.h"
#include "qwm/agent_registry.h"
#include "qwm/config.h"
#include "qwm/run_config.h"
#include "tools/command_registry.h"

namespace {

struct ShowOptions {
  std::vector<std::string> files;
  std::vector<std::string> overrides;
  bool comments = false;
};

qwm::cli::Command config_show("config show", "print the resolved run config (files, then key=value)",
    [](CLI::App& cmd) {
      auto options = std::make_shared<ShowOptions>();
      cmd.add_option("--config", options->files, "YAML config file (repeat: merged left to right)")->allow_extra_args(false);
      cmd.add_option("overrides", options->overrides, "key=value overrides");
      cmd.add_flag("--comments", options->comments, "print each key's documentation");
      cmd.callback([options] {
        auto run = qwm::load_run_config(options->files, options->overrides);
        std::cout << qwm::dump_run_config(run, options->comments);
      });
    });

qwm::cli::Command config_keys("config keys", "list every config key with type and default",
    [](CLI::App& cmd) {
      cmd.callback([] {
        qwm::RunConfig defaults;
        for (const auto& info : qwm::config::list_keys(qwm::config::describer(defaults)))
          std::cout << info.key << " (" << info.type << ", default " << info.default_value
                    << "): " << info.doc << "\n";
      });
    });

qwm::cli::Command config_reference("config reference", "print the config reference as markdown",
    [](CLI::App& cmd) { cmd.callback([] { std::cout << qwm::config_reference_markdown(); }); });

qwm::cli::Command config_agents("config agents", "list the registered agents: kind, summary, config sections, export, pixels",
    [](CLI::App& cmd) {
      cmd.callback([] {
        for (const auto& a : qwm::agent_registry())
          fmt::print("{}: {} (sections: {}; export: {}; pixels: {})\n", a.kind, a.summary, fmt::join(a.config_sections, ", "),
                     a.exports ? "yes" : "no", a.pixels ? "yes" : "no");
      });
    });

const char* suite_name(qwm::envs::TaskSuite suite) {
  switch (suite) {
    case qwm::envs::TaskSuite::robomimic: return "Robomimic";
    case qwm::envs::TaskSuite::libero: return "LIBERO, pixels";
    case qwm::envs::TaskSuite::toy: return "toy";
  }
  return "?";
}

qwm::cli::Command config_tasks("config tasks", "list the registered tasks: suite, env name, scripted expert, dense reward",
    [](CLI::App& cmd) {
      cmd.callback([] {
        for (const auto& t : qwm::envs::task_registry())
          fmt::print("{}: {}; env name {}; expert: {}; dense reward: {}\n", t.name, suite_name(t.suite),
                     qwm::envs::robosuite_name(t.name), t.make_expert ? "yes" : "no", t.dense_reward ? "yes" : "no");
      });
    });

}  // namespace
