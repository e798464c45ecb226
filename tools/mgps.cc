// mgps: one program, one subcommand per pipeline stage (like git).
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <string>

#include "core/error.h"
#include "datasets/datasets_commands.h"
#include "simulation/simulation_commands.h"
#include "tools/commands.h"

namespace {

struct Stage {
  const char* name;
  const char* summary;
  int (*run)(int, const char* const*);
};

const Stage kStages[] = {
    {"synth", "generate a synthetic capture (database sweep or test session) with ground truth",
     mgps::SynthCommand},
    {"features", "extract SIFT features of every frame of a capture", mgps::FeaturesCommand},
    {"import-microgps", "convert a Micro-GPS dataset (database.txt, *.test) to a capture",
     mgps::ImportMicroGpsCommand},
    {"export-microgps", "write a capture in the Micro-GPS layout", mgps::ExportMicroGpsCommand},
    {"textures", "render a contact sheet of all texture families", mgps::TexturesCommand},
    {"match", "match each frame with its next few and chain initial poses", mgps::MatchCommand},
    {"loops", "zig-zag loop closure: match overlapping frames of neighbouring sweeps",
     mgps::LoopsCommand},
    {"optimize", "bundle-optimize the frame poses of one region (or all) with Ceres",
     mgps::OptimizeCommand},
    {"link", "link the regions into global maps: poses.csv and database.txt", mgps::LinkCommand},
    {"mosaic", "render the map as a tiled pyramidal BigTIFF and a PNG preview", mgps::MosaicCommand},
    {"georef", "anchor the map on the globe from ground control points (WORK/geo_anchor.txt)",
     mgps::GeorefCommand},
    {"pca", "train a PCA basis on descriptors sampled from several captures", mgps::PcaCommand},
    {"build-db", "build the localization database (.mgpsdb) from map images and poses",
     mgps::BuildDbCommand},
    {"locate", "localize query frames in a .mgpsdb map with no initial guess", mgps::LocateCommand},
    {"track", "localize a sequence frame by frame near the previous poses (global when lost)",
     mgps::TrackCommand},
    {"simulate-path", "simulate a robot that follows a path on mgps fixes and drifting wheel odometry",
     mgps::SimulatePathCommand},
    {"eval", "check localized poses with the paper's protocol (and the truth when known)",
     mgps::EvalCommand},
    {"report", "write the report of an evaluation (md, html, json, figures), or a summary table",
     mgps::ReportCommand},
};

void PrintUsage(std::FILE* out) {
  std::fprintf(out,
               "usage: mgps <stage> [options]    (mgps <stage> --help for its options)\n\n"
               "mgps maps ground texture seen by a downward camera and localizes single frames in\n"
               "that map (Micro-GPS, Zhang et al. ICRA 2019).\n\nstages:\n");
  for (const Stage& s : kStages) std::fprintf(out, "  %-17s %s\n", s.name, s.summary);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h") ||
      !std::strcmp(argv[1], "help")) {
    PrintUsage(argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string name = argv[1];
  for (const Stage& s : kStages) {
    if (name != s.name) continue;
    try {
      return s.run(argc - 1, argv + 1);
    } catch (const mgps::UsageError& e) {
      std::fprintf(stderr, "mgps %s: %s\n", s.name, e.what());
      return 2;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "mgps %s: error: %s\n", s.name, e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "mgps: unknown stage '%s'\n\n", name.c_str());
  PrintUsage(stderr);
  return 2;
}
