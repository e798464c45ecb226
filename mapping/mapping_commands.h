// The stage programs of the mapping module (`mgps match`, `mgps loops`), called by the mgps
// dispatcher with argv[0] the stage name. They return the exit code and throw FileError /
// UsageError on bad input.
#pragma once

namespace mgps {

int MatchCommand(int argc, const char* const* argv);
int LoopsCommand(int argc, const char* const* argv);

}  // namespace mgps
