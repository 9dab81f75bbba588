// `qwm config show|keys|reference`: the resolved run config, its keys, and the markdown reference.
#include <iostream>
#include <string>
#include <vector>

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

}  // namespace
