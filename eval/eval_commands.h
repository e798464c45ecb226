// The stage programs of the eval module (`mgps eval`, `mgps report`), called by the dispatcher
// with argv[0] the stage name; they return the exit code and throw on bad input.
#pragma once

namespace mgps {

int EvalCommand(int argc, const char* const* argv);
int ReportCommand(int argc, const char* const* argv);

}  // namespace mgps
