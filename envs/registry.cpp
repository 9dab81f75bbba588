#include "envs/env.h"

#include "envs/tasks/tasks.h"

#include <fmt/format.h>

#include <functional>
#include <stdexcept>

namespace qwm::envs {
namespace {

using Factory = std::function<std::unique_ptr<Env>(const EnvOptions&)>;

const std::vector<std::pair<std::string, Factory>>& factories() {
  static const std::vector<std::pair<std::string, Factory>> table = {
      {"lift", tasks::make_lift},
      {"can", tasks::make_can},
      {"square", tasks::make_square},
      {"tool_hang", tasks::make_tool_hang},
      {"libero_2", tasks::make_libero_2},
      {"libero_28", tasks::make_libero_28},
      {"libero_29", tasks::make_libero_29},
      {"libero_60", tasks::make_libero_60},
      {"libero_79", tasks::make_libero_79},
      {"reach1d", tasks::make_reach1d},
  };
  return table;
}

}  // namespace

std::vector<std::string> env_names() {
  std::vector<std::string> names;
  for (const auto& entry : factories()) names.push_back(entry.first);
  return names;
}

std::unique_ptr<Env> make_env(const std::string& name, const EnvOptions& options) {
  for (const auto& [key, factory] : factories()) {
    if (key == name) return factory(options);
  }
  throw std::invalid_argument(fmt::format("unknown env '{}'; valid envs: {}", name,
                                          fmt::join(env_names(), ", ")));
}

}  // namespace qwm::envs
