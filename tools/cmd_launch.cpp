// `qwm launch --nproc N -- <qwm command>`: starts N copies of this program on this machine with
// the variables torchrun sets (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), waits for
// them, and stops the others as soon as one fails (docs/distributed.md).
#include <arpa/inet.h>
#include <fmt/format.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tools/command_registry.h"

namespace {

struct LaunchArgs {
  int nproc = 2;
  int port = 0;
  std::vector<std::string> command;
};

// A TCP port on loopback that nothing listens on now (the kernel's pick).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw std::runtime_error("qwm launch: cannot open a socket to find a free port: pass --master-port");
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0;
  ::close(fd);
  if (!ok) throw std::runtime_error("qwm launch: cannot find a free port on 127.0.0.1: pass --master-port");
  return ntohs(address.sin_port);
}

std::string describe(int status) {
  if (WIFEXITED(status)) return fmt::format("exited with code {}", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return fmt::format("was killed by signal {}", WTERMSIG(status));
  return "stopped";
}

int exit_code(int status) { return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status); }

int launch(const LaunchArgs& args) {
  if (args.command.empty()) throw std::runtime_error("qwm launch: give the command after --, e.g. qwm launch --nproc 2 -- train-wm ...");
  if (args.command.front() == "launch") throw std::runtime_error("qwm launch: the command cannot be another launch");
  const int port = args.port > 0 ? args.port : free_port();
  std::vector<std::string> argv_strings{"qwm"};
  argv_strings.insert(argv_strings.end(), args.command.begin(), args.command.end());
  std::vector<pid_t> children;
  for (int rank = 0; rank < args.nproc; ++rank) {
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error(fmt::format("qwm launch: cannot start rank {}", rank));
    if (pid == 0) {
      ::setenv("RANK", std::to_string(rank).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(args.nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      std::vector<char*> argv;
      for (auto& s : argv_strings) argv.push_back(s.data());
      argv.push_back(nullptr);
      ::execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "qwm launch: rank %d: cannot run /proc/self/exe\n", rank);
      std::_Exit(127);
    }
    children.push_back(pid);
  }
  // Wait for all; the first failure stops the others (SIGTERM, then SIGKILL after 10 s).
  int result = 0;
  size_t running = children.size();
  bool stopping = false;
  auto stop_deadline = std::chrono::steady_clock::now();
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, stopping ? WNOHANG : 0);
    if (pid == 0) {  // stopping: nothing ended yet
      if (std::chrono::steady_clock::now() > stop_deadline)
        for (pid_t child : children)
          if (child > 0) ::kill(child, SIGKILL);
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    if (pid < 0) break;
    for (size_t rank = 0; rank < children.size(); ++rank) {
      if (children[rank] != pid) continue;
      children[rank] = -1;
      --running;
      if (status != 0 && result == 0) {
        result = exit_code(status);
        if (running > 0) std::fprintf(stderr, "qwm launch: rank %zu %s; stopping the other ranks\n", rank, describe(status).c_str());
        for (pid_t child : children)
          if (child > 0) ::kill(child, SIGTERM);
        stopping = true;
        stop_deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
      }
    }
  }
  return result;
}

qwm::cli::Command launch_command(
    "launch",
    "run a command as N cooperating processes on this machine: qwm launch --nproc N -- train-wm ... (docs/distributed.md)",
    [](CLI::App& cmd) {
      auto args = std::make_shared<LaunchArgs>();
      cmd.add_option("--nproc", args->nproc, "processes (ranks 0 .. N-1)")->check(CLI::Range(1, 1024));
      cmd.add_option("--master-port", args->port, "rank 0's TCP port on 127.0.0.1 (default: a free one)")
          ->check(CLI::Range(1, 65535));
      cmd.add_option("command", args->command, "the qwm command and its arguments, after --")->required();
      cmd.callback([args] {
        const int code = launch(*args);
        if (code != 0) std::exit(code);
      });
    });

}  // namespace
