// libFuzzer target: the run config (qwm/run_config.h, qwm/config.h). The input is read twice:
//   1. as a YAML config file (qwm::load_run_config({file}, {})),
//   2. as key=value overrides, one a line (qwm::load_run_config({}, lines)).
// Documented answer to bad input: config::ConfigError. A config that loads is dumped and must
// load back to the same dump (a resolved config.yaml is what `qwm train --resume` reads).
#include <cstdint>
#include <string>
#include <vector>

#include "fuzz_common.h"
#include "qwm/config.h"
#include "qwm/run_config.h"

namespace {

void check_round_trip(qwm::RunConfig& loaded) {
  const std::string dumped = qwm::dump_run_config(loaded);
  qwm::RunConfig again;
  try {
    qwm::config::load_yaml_text(qwm::config::describer(again), dumped);
  } catch (const std::exception& e) {
    qwm::fuzz::finding("run config round trip", std::string("the dump does not load back: ") +
                                                    e.what() + "\n" + dumped);
  }
  const std::string redumped = qwm::dump_run_config(again);
  if (redumped != dumped)
    qwm::fuzz::finding("run config round trip",
                       "the dump loads back to another config:\n" + dumped + "---\n" + redumped);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = qwm::fuzz::temp_path("config.yaml");
  const std::string text(reinterpret_cast<const char*>(data), size);

  qwm::fuzz::write_file(path, text.data(), text.size());
  qwm::fuzz::expect_documented<qwm::config::ConfigError>("load_run_config(file)", [&] {
    auto config = qwm::load_run_config({path}, {});
    check_round_trip(config);
  });

  std::vector<std::string> overrides;
  size_t start = 0;
  while (start <= text.size()) {
    const size_t end = std::min(text.find('\n', start), text.size());
    if (end > start) overrides.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  qwm::fuzz::expect_documented<qwm::config::ConfigError>("load_run_config(overrides)", [&] {
    auto config = qwm::load_run_config({}, overrides);
    check_round_trip(config);
  });
  return 0;
}
