// The stage commands of the `mgps` program, one commands file per module (tools/*_commands.cc;
// the datasets module's are datasets/datasets_commands.h). Each is called by the dispatcher
// (tools/mgps.cc) with argv[0] the stage name, parses its flags, calls the stage of its
// module's library and prints the summary; it returns the exit code (0 also for --help) and
// throws FileError / UsageError on bad input.
#pragma once

namespace mgps {

// tools/mapping_commands.cc: `mgps features`, `mgps match`, `mgps loops`.
int FeaturesCommand(int argc, const char* const* argv);
int MatchCommand(int argc, const char* const* argv);
int LoopsCommand(int argc, const char* const* argv);

// tools/stitching_commands.cc: `mgps optimize`, `mgps link`, `mgps mosaic`, `mgps georef`.
int OptimizeCommand(int argc, const char* const* argv);
int LinkCommand(int argc, const char* const* argv);
int MosaicCommand(int argc, const char* const* argv);
int GeorefCommand(int argc, const char* const* argv);

// tools/database_commands.cc: `mgps pca`, `mgps build-db`, `mgps locate`, `mgps track`.
int PcaCommand(int argc, const char* const* argv);
int BuildDbCommand(int argc, const char* const* argv);
int LocateCommand(int argc, const char* const* argv);
int TrackCommand(int argc, const char* const* argv);

// tools/eval_commands.cc: `mgps eval`, `mgps report`.
int EvalCommand(int argc, const char* const* argv);
int ReportCommand(int argc, const char* const* argv);

}  // namespace mgps
