// Progress of a long loop: count, rate and time left, printed to stderr at most twice a second
// (on a terminal, rewriting one line; otherwise a line every 10%). Thread-safe.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <mutex>
#include <string>

namespace mgps {

// Library functions report progress through this callback (done, total) instead of printing.
using ProgressCallback = std::function<void(size_t done, size_t total)>;

class Progress {
 public:
  // label: what is counted ("frames"); total: how many; silent when --quiet is set.
  Progress(std::string label, size_t total);
  ~Progress();
  // Counts n more items done.
  void Add(size_t n = 1);
  // Prints the final line (once).
  void Finish();
  // A callback that sets the count to `done`.
  ProgressCallback Callback();
  double elapsed_seconds() const;

 private:
  void Print(bool final_line);

  std::string label_;
  size_t total_;
  size_t done_ = 0;
  bool finished_ = false;
  bool tty_;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_print_;
  std::mutex mutex_;
};

}  // namespace mgps
