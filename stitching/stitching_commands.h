// The stage programs of the stitching module (`mgps optimize`, `mgps link`, `mgps mosaic`,
// `mgps georef`),
// called by the mgps dispatcher with argv[0] the stage name. They return the exit code and
// throw FileError / UsageError on bad input.
#pragma once

namespace mgps {

int OptimizeCommand(int argc, const char* const* argv);
int LinkCommand(int argc, const char* const* argv);
int MosaicCommand(int argc, const char* const* argv);
int GeorefCommand(int argc, const char* const* argv);

}  // namespace mgps
