// mgps: one program, one subcommand per pipeline stage (like git).
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <string>

#include "core/error.h"
#include "datasets/datasets_commands.h"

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
