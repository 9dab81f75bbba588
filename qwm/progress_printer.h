#pragma once
// One progress line on stderr for the long commands (train, collect, train-vwm): on a terminal it
// is redrawn in place at most twice a second; otherwise (a log file, a pipe) it is one full line
// per `log_interval_seconds`, so that a log reads line by line (docs/training.md, "Progress").
#include <chrono>
#include <string>

namespace qwm {

class ProgressPrinter {
 public:
  explicit ProgressPrinter(double log_interval_seconds = 30);
  // Prints `line` when the last print is old enough (always when `force`); returns whether it did.
  bool print(const std::string& line, bool force = false);
  void finish() const;  // ends a redrawn line
  bool terminal() const { return terminal_; }

 private:
  bool terminal_;
  std::chrono::duration<double> interval_;
  std::chrono::steady_clock::time_point last_;
  bool printed_ = false;
};

}  // namespace qwm
