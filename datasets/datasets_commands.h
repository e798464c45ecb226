// The stage programs of the datasets module, called by the `mgps` dispatcher with argv[0] the
// stage name. Each parses its options, checks them, calls the library and prints a summary;
// it returns the exit code (0 also for --help) and throws FileError / UsageError on bad input.
#pragma once

namespace mgps {

int ImportMicroGpsCommand(int argc, const char* const* argv);
int ExportMicroGpsCommand(int argc, const char* const* argv);

}  // namespace mgps
