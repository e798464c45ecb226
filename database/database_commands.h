// The stage programs of the database module (`mgps pca`, `mgps build-db`, `mgps locate`),
// called by the `mgps` dispatcher with argv[0] the stage name. Each parses its options, calls
// the library (pca.h, stages.h) and prints a summary; returns the exit code.
#pragma once

namespace mgps {

int PcaCommand(int argc, const char* const* argv);
int BuildDbCommand(int argc, const char* const* argv);
int LocateCommand(int argc, const char* const* argv);
int TrackCommand(int argc, const char* const* argv);

}  // namespace mgps
