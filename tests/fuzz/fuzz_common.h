#pragma once
// Shared by the libFuzzer targets of tests/fuzz/ (tests/fuzz/CMakeLists.txt).
//
// A reader answers bad input with an exception: any std::exception is accepted. With
// QWM_FUZZ_STRICT=1 in the environment the documented contract is checked too: an exception of
// another type than the reader documents, or a message of more than one line, aborts (a finding).
// QWM_FUZZ_VERBOSE=1 prints every exception (to see why seeds are rejected).
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <typeinfo>
#include <vector>

namespace qwm::fuzz {

inline bool env_flag(const char* name) {
  const char* text = std::getenv(name);
  return text && std::string(text) == "1";
}
inline bool strict() {
  static const bool value = env_flag("QWM_FUZZ_STRICT");
  return value;
}
inline bool verbose() {
  static const bool value = env_flag("QWM_FUZZ_VERBOSE");
  return value;
}

// <TMPDIR or /tmp>/qwm_fuzz_<pid>_<name>: one per process, so parallel fuzzers do not collide.
// Removed (with what is under it) when the process exits normally.
inline std::string temp_path(const std::string& name) {
  struct Cleanup {
    std::vector<std::string> paths;
    ~Cleanup() {
      std::error_code ec;
      for (const auto& path : paths) std::filesystem::remove_all(path, ec);
    }
  };
  static Cleanup cleanup;
  const char* dir = std::getenv("TMPDIR");
  cleanup.paths.push_back(std::string(dir && *dir ? dir : "/tmp") + "/qwm_fuzz_" +
                          std::to_string(::getpid()) + "_" + name);
  return cleanup.paths.back();
}

inline void write_file(const std::string& path, const void* data, size_t size) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  if (!out) {
    std::fprintf(stderr, "fuzz: cannot write the temp file %s\n", path.c_str());
    std::abort();
  }
}

[[noreturn]] inline void finding(const char* what, const std::string& detail) {
  std::fprintf(stderr, "\nfuzz finding in %s: %s\n", what, detail.c_str());
  std::fflush(stderr);
  std::abort();
}

// Runs `call`; accepts any std::exception (in strict mode only the Documented types, with a
// one-line message); anything else thrown is a finding.
template <class... Documented, class Call>
void expect_documented(const char* what, Call&& call) {
  try {
    call();
  } catch (const std::exception& e) {
    if (verbose()) std::fprintf(stderr, "%s: %s: %s\n", what, typeid(e).name(), e.what());
    if (!strict()) return;
    const bool documented = (... || (dynamic_cast<const Documented*>(&e) != nullptr));
    const std::string message = e.what();
    if (!documented)
      finding(what, std::string("undocumented exception type ") + typeid(e).name() + ": " + message);
    if (message.find('\n') != std::string::npos)
      finding(what, "error message of more than one line: " + message);
  } catch (...) {
    finding(what, "an exception that is not a std::exception escaped");
  }
}

}  // namespace qwm::fuzz
