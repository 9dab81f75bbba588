// The qwm program: one binary, subcommands registered by the files beside this one.
#include <torch/torch.h>

#include <csignal>
#include <cstdlib>
#include <iostream>
#include <string>

#include "qwm/device.h"
#include "qwm/runtime.h"
#include "tools/command_registry.h"

namespace {

// CLI11 reports a mistyped command as "A subcommand is required"; say which word is wrong and list
// the valid ones instead. Walks the positional words down the command tree.
void check_command_words(CLI::App& app, int argc, char** argv) {
  CLI::App* current = &app;
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word == "--") return;
    if (!word.empty() && word[0] == '-') {
      if ((word == "--threads" || word == "--device") && current == &app) ++i;  // skip its value
      continue;
    }
    const auto children = current->get_subcommands([](CLI::App*) { return true; });
    if (children.empty()) return;  // a leaf command: the rest are its arguments
    CLI::App* next = nullptr;
    std::string names;
    for (CLI::App* child : children) {
      if (child->check_name(word)) next = child;
      names += (names.empty() ? "" : ", ") + child->get_name();
    }
    if (!next) {
      const std::string where = current == &app ? "qwm" : "qwm " + current->get_name();
      throw CLI::ValidationError("unknown command '" + word + "' for '" + where +
                                 "'; valid commands: " + names);
    }
    current = next;
  }
}

// Commands that join a process group when started as several processes (docs/distributed.md).
// Any other one started so would run N times over the same files: it is refused.
void check_distributed_command(int argc, char** argv) {
  const char* world_size = std::getenv("WORLD_SIZE");
  if (world_size == nullptr || std::string(world_size).empty() || std::string(world_size) == "1") return;
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word == "--threads" || word == "--device") {
      ++i;
      continue;
    }
    if (!word.empty() && word[0] == '-') continue;
    if (word == "train-wm" || word == "train-vwm" || word == "train") return;
    throw CLI::ValidationError("WORLD_SIZE=" + std::string(world_size) + " is set but 'qwm " + word +
                               "' runs as one process (several: train-wm, train-vwm, train); unset WORLD_SIZE");
  }
}

}  // namespace

int main(int argc, char** argv) {
  // Past a file-size limit (ulimit -f) a write then fails with EFBIG, which the writers report
  // with the file's name, instead of the signal killing the process mid-write.
  std::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{"QWM: Q-learning with world models (train, evaluate, benchmark, deploy)", "qwm"};
  app.set_version_flag("--version", std::string(QWM_VERSION));
  app.require_subcommand(1);
  int threads = qwm::default_thread_count();
  app.add_option("--threads", threads,
                 "LibTorch intra-op threads (default: $QWM_THREADS or 1; measured faster on "
                 "small matrices, see docs/performance.md)")
      ->check(CLI::Range(1, 256));
  std::string device;
  app.add_option("--device", device,
                 "torch device for every config this run loads: cpu, cuda or cuda:N (replaces the config's "
                 "`device`; cuda is cuda:LOCAL_RANK)")
      ->check([](const std::string& name) { return qwm::is_device_name(name) ? "" : "use cpu, cuda or cuda:N"; });
  bool default_malloc = false;
  app.add_flag("--default-malloc", default_malloc,
               "leave glibc's allocator as it is (by default QWM keeps freed memory for reuse; "
               "see docs/performance.md)");
  app.parse_complete_callback([&] {
    qwm::set_thread_count(threads);
    qwm::set_device_override(device);
    qwm::keep_freed_memory(!default_malloc);
  });
  qwm::cli::install_commands(app);
  try {
    check_command_words(app, argc, argv);
    check_distributed_command(argc, argv);
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);  // --help, --version
  } catch (const CLI::ParseError& e) {
    std::cerr << "qwm: error: " << e.what() << " (see 'qwm --help')\n";
    return e.get_exit_code() == 0 ? 2 : e.get_exit_code();
  } catch (const c10::Error& e) {
    std::cerr << "qwm: error: " << e.what_without_backtrace() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "qwm: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
