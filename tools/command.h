// What the stage commands of the `mgps` program share: they parse flags, call a stage of the
// library and print its summary (docs/design.md section 2); nothing here does a stage's work.
#pragma once

#include <string>
#include <vector>

#include "core/error.h"
#include "core/options.h"
#include "core/progress.h"

namespace mgps {

// Binds --capture and --work, both required, to the capture and work folders of a stage over
// one capture (options->capture, options->work).
template <typename Options>
void AddCaptureWorkFlags(ArgParser* p, Options* options, const std::string& work_help = "work folder") {
  p->AddRequired("capture", &options->capture, "capture folder");
  p->AddRequired("work", &options->work, work_help);
}

// Binds the flags of the map a stage reads (options->capture, work, poses, microgps): a mapped
// capture with its work folder and where its poses come from, or a Micro-GPS dataset.
template <typename Options>
void AddMapFlags(ArgParser* p, Options* options) {
  p->Add("capture", &options->capture, "map capture folder");
  p->Add("work", &options->work, "map work folder (features/, poses.csv)");
  p->Add("poses", &options->poses, "map poses: 'truth' or a poses.csv (default WORK_DIR/poses.csv)");
  p->Add("microgps", &options->microgps, "or a Micro-GPS dataset root as the map (database.txt)");
}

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

}  // namespace mgps
