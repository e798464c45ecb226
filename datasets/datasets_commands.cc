#include "datasets/datasets_commands.h"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "datasets/capture.h"
#include "datasets/microgps.h"

namespace mgps {
namespace fs = std::filesystem;

int ImportMicroGpsCommand(int argc, const char* const* argv) {
  ImportMicroGpsOptions o;
  ArgParser p("mgps import-microgps --microgps DATASET_DIR --out CAPTURE_DIR [options]",
              "Converts a public Micro-GPS dataset (database.txt, *.test) into a capture folder.\n"
              "Database poses become the frames' poses (truth_source microgps-database); with\n"
              "--test-list the frames of that .test list are imported as a test session.");
  p.AddRequired("microgps", &o.root, "Micro-GPS dataset root");
  p.AddRequired("out", &o.out, "output capture folder");
  p.Add("test-list", &o.test_list, "a .test list (relative to the root) to import instead");
  p.Add("mm-per-px", &o.mm_per_px, "ground mm per pixel");
  p.Add("texture", &o.texture, "texture name to record");
  p.Add("link-images", &o.link_images, "hard-link images instead of copying");
  if (!p.Parse(argc, argv)) return 0;
  const Capture c = ImportMicroGps(o);
  LogSummary("import-microgps: " + std::to_string(c.frames.size()) + " frames -> " + o.out);
  return 0;
}

int ExportMicroGpsCommand(int argc, const char* const* argv) {
  ExportMicroGpsOptions o;
  ArgParser p("mgps export-microgps --capture CAPTURE_DIR --out DATASET_DIR [options]",
              "Writes a capture in the public Micro-GPS layout: database.txt with database/\n"
              "images (poses from the capture's truth or --poses), and with --test-capture a\n"
              "sequence folder and its .test list.");
  p.AddRequired("capture", &o.capture, "database capture folder");
  p.AddRequired("out", &o.out, "output dataset root");
  p.Add("poses", &o.poses_csv, "poses.csv (index,x,y,theta) to use instead of the truth");
  p.Add("test-capture", &o.test_capture, "test session capture to export as a .test list");
  if (!p.Parse(argc, argv)) return 0;
  ExportMicroGps(o);
  LogSummary("export-microgps: wrote " + o.out);
  return 0;
}

}  // namespace mgps
