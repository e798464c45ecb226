#include "core/progress.h"

#include <unistd.h>

#include <cstdio>

#include "core/log.h"

namespace mgps {

ProgressCallback StageProgress::Loop(const std::string&) const { return nullptr; }

ConsoleProgress::~ConsoleProgress() { Finish(); }

ProgressCallback ConsoleProgress::Loop(const std::string& label) const {
  return [this, label](size_t done, size_t total) { Report(label, done, total); };
}

void ConsoleProgress::Report(const std::string& label, size_t done, size_t total) const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!line_ || label != label_) {
    if (line_) line_->Finish();
    line_ = std::make_unique<Progress>(label, total);
    line_->StartFrom(done);
    label_ = label;
  }
  line_->Callback()(done, total);
}

void ConsoleProgress::Finish() const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (line_) line_->Finish();
}

Progress::Progress(std::string label, size_t total)
    : label_(std::move(label)),
      total_(total),
      tty_(isatty(STDERR_FILENO)),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {}

Progress::~Progress() { Finish(); }

double Progress::elapsed_seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::StartFrom(size_t done) {
  std::lock_guard<std::mutex> lock(mutex_);
  base_ = done;
}

void Progress::Add(size_t n) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  Print(false);
}

ProgressCallback Progress::Callback() {
  return [this](size_t done, size_t total) {
    std::lock_guard<std::mutex> lock(mutex_);
    done_ = done;
    total_ = total;
    Print(false);
  };
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  Print(true);
}

void Progress::Print(bool final_line) {
  if (IsQuiet()) return;
  const auto now = std::chrono::steady_clock::now();
  const int decile = total_ ? static_cast<int>(10 * done_ / total_) : 10;
  if (!final_line) {
    if (tty_ && now - last_print_ < std::chrono::milliseconds(500)) return;
    if (!tty_ && (decile == last_decile_ || done_ >= total_)) return;
  }
  last_print_ = now;
  last_decile_ = decile;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double rate = elapsed > 0 && done_ > base_ ? (done_ - base_) / elapsed : 0.0;
  char line[256];
  if (!final_line && !(rate > 0)) {
    std::snprintf(line, sizeof(line), "  %zu/%zu %s (%3.0f%%)", done_, total_, label_.c_str(),
                  total_ ? 100.0 * done_ / total_ : 100.0);
  } else if (final_line) {
    std::snprintf(line, sizeof(line), "  %zu/%zu %s in %s (%.2f/s)", done_, total_,
                  label_.c_str(), FormatDuration(elapsed).c_str(), rate);
  } else {
    const double left = rate > 0 && total_ > done_ ? (total_ - done_) / rate : 0.0;
    std::snprintf(line, sizeof(line), "  %zu/%zu %s (%3.0f%%) %.2f/s, %s left", done_, total_,
                  label_.c_str(), total_ ? 100.0 * done_ / total_ : 100.0, rate,
                  FormatDuration(left).c_str());
  }
  std::fprintf(stderr, tty_ ? "\r%-78s%s" : "%s%s\n", line, tty_ && final_line ? "\n" : "");
  std::fflush(stderr);
}

}  // namespace mgps
