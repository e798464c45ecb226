// What the stage commands of the `mgps` program share: they parse flags, call a stage of the
// library and print its summary (docs/design.md section 2); nothing here does a stage's work.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"
#include "core/options.h"
#include "core/progress.h"
#include "datasets/capture.h"

namespace mgps {

// The flags of a stage over one capture and its work folder: --capture and --work, required.
struct CaptureWorkFlags {
  std::string capture;
  std::string work;

  void AddTo(ArgParser* p, const std::string& work_help = "work folder") {
    p->AddRequired("capture", &capture, "capture folder");
    p->AddRequired("work", &work, work_help);
  }
  Capture Read() const { return ReadCapture(capture); }
};

// Parses the flags and checks the options: false when --help was asked (the command then returns
// 0). Throws UsageError("STAGE: invalid options ...") when options.Check() fails (it said why).
template <typename Options>
bool ParseStageFlags(ArgParser* p, int argc, const char* const* argv, const Options& options,
                     const std::string& stage) {
  if (!p->Parse(argc, argv)) return false;
  if (!options.Check()) throw UsageError(stage + ": invalid options (see message above)");
  return true;
}

// "a,b,,c" -> {"a", "b", "c"}.
std::vector<std::string> SplitCommaList(const std::string& text);

// A progress line that appears with the first report, so that a stage failing on its inputs
// prints only its error.
class LazyProgress {
 public:
  explicit LazyProgress(std::string label) : label_(std::move(label)) {}
  ProgressCallback Callback() {
    return [this](size_t done, size_t total) {
      std::call_once(once_, [&] { progress_ = std::make_unique<Progress>(label_, total); });
      progress_->Callback()(done, total);
    };
  }
  void Finish() {
    if (progress_) progress_->Finish();
  }

 private:
  std::string label_;
  std::once_flag once_;
  std::unique_ptr<Progress> progress_;
};

}  // namespace mgps
