#include "qwm/progress_printer.h"

#include <unistd.h>

#include <cstdio>

namespace qwm {

ProgressPrinter::ProgressPrinter(double log_interval_seconds)
    : terminal_(::isatty(STDERR_FILENO) == 1),
      interval_(terminal_ ? 0.5 : log_interval_seconds),
      last_(std::chrono::steady_clock::now()) {}

bool ProgressPrinter::print(const std::string& line, bool force) {
  const auto now = std::chrono::steady_clock::now();
  if (!force && printed_ && now - last_ < interval_) return false;
  last_ = now;
  printed_ = true;
  std::fprintf(stderr, terminal_ ? "\r%s   " : "%s\n", line.c_str());
  std::fflush(stderr);
  return true;
}

void ProgressPrinter::finish() const {
  if (terminal_ && printed_) std::fputc('\n', stderr);
}

}  // namespace qwm
