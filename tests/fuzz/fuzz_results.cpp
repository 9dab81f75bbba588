// libFuzzer target: the results store and the sweep plans (qwm/results/). The input is read
//   1. by qwm::results::from_json_text as a result record (results/<study>/.../s<seed>.json), and,
//      when it parses, written back and read again (a record must survive its own round trip);
//   2. as a sweep plan file (plans/<name>.yaml) by load_plan, and when that loads, expanded into
//      its cells with each system parsed.
// Documented answer to bad input: std::runtime_error or std::invalid_argument (config::ConfigError
// is a runtime_error). Seeds: corpus/fuzz_results/, the repository's results/ and plans/.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "fuzz_common.h"
#include "qwm/results/result_store.h"
#include "qwm/results/sweep_plan.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace results = qwm::results;
  const std::string text(reinterpret_cast<const char*>(data), size);
  qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument>("result record", [&] {
    const auto record = results::from_json_text(text, "fuzz input");
    const auto again = results::from_json_text(results::to_json_text(record), "its round trip");
    if (results::to_json_text(again) != results::to_json_text(record))
      qwm::fuzz::finding("result record", "a record changed in its own round trip");
  });
  static const std::string path = qwm::fuzz::temp_path("plan.yaml");
  qwm::fuzz::write_file(path, data, size);
  qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument>("sweep plan", [&] {
    const auto plan = results::load_plan(path);
    for (const auto& system : plan.systems) results::parse_system(system);
    results::expand_plan(plan, "runs");
  });
  return 0;
}
