// Progress of a long loop: count, rate and time left, printed to stderr at most twice a second
// (on a terminal, rewriting one line; otherwise a line every 10%). Thread-safe.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

namespace mgps {

// Library functions report progress through this callback (done, total) instead of printing.
using ProgressCallback = std::function<void(size_t done, size_t total)>;

// What a stage reports while it runs: the progress of each of its long loops, named by what they
// count ("frames", "repeat check"). Every stage is `XSummary RunXStage(const XOptions& options,
// const StageProgress& progress = {})` (docs/design.md section 2); it hands progress.Loop(label)
// to the library functions it calls. This base reports nothing (tests); the program's commands
// print a line per loop (ConsoleProgress in tools/command.h). Loop() and its callbacks may be
// called from several threads.
class StageProgress {
 public:
  virtual ~StageProgress() = default;
  // The callback of the loop `label` (an empty callback: nothing is reported).
  virtual ProgressCallback Loop(const std::string& label) const;
};

// The loops of a stage run inside another stage, reported by the outer one with their labels
// prefixed ("map " + "frames"): e.g. the map that `mgps simulate-path` builds with the features
// and build-db stages. Holds a reference to `outer`, which must outlive it.
class NestedProgress : public StageProgress {
 public:
  NestedProgress(const StageProgress& outer, std::string prefix) : outer_(outer), prefix_(std::move(prefix)) {}
  ProgressCallback Loop(const std::string& label) const override { return outer_.Loop(prefix_ + label); }

 private:
  const StageProgress& outer_;
  std::string prefix_;
};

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
  // The loop was `done` items in when this line began (a line started at the loop's first
  // report): rates count the items since, and a line with none since shows no rate.
  void StartFrom(size_t done);

 private:
  void Print(bool final_line);

  std::string label_;
  size_t total_;
  size_t done_ = 0;
  size_t base_ = 0;
  bool finished_ = false;
  bool tty_;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_print_;
  std::mutex mutex_;
};

// The progress of a stage on stderr, as the program's commands print it: a Progress line per
// loop, started at the loop's first report (so a stage that fails on its inputs prints only its
// error) and finished when another loop reports, at Finish() or on destruction, so a temporary
// (`RunXStage(options, ConsoleProgress())`) has finished its last line when the stage returns.
class ConsoleProgress : public StageProgress {
 public:
  ConsoleProgress() = default;
  ~ConsoleProgress() override;
  ProgressCallback Loop(const std::string& label) const override;
  // Finishes the line of the loop that reported last.
  void Finish() const;

 private:
  void Report(const std::string& label, size_t done, size_t total) const;

  mutable std::mutex mutex_;
  mutable std::string label_;
  mutable std::unique_ptr<Progress> line_;
};

}  // namespace mgps
