// The public Micro-GPS dataset layout (read and write), and conversion to and from captures.
//
//   ROOT/database.txt   pairs of lines: a relative image path, then 9 floats, the row-major 3x3
//                       map_from_frame in pixels
//   ROOT/*.test         one relative image path per line (test frames have no pose)
//   *.bin               optional precomputed features: int32 N, int32 D, then per feature
//                       5 floats (x, y, angle rad, scale, strength) and D descriptor floats
#pragma once

#include <string>
#include <vector>

#include "core/features.h"
#include "core/rigid2.h"
#include "datasets/capture.h"

namespace mgps {

struct MicroGpsImage {
  std::string path;  // relative to the dataset root
  Rigid2 map_from_frame;
};

// Throws FileError naming the file and line for a missing file, an odd line count, a matrix
// that is not 9 finite numbers or not rigid (last row must be 0 0 1), or a translation beyond
// kMaxCoordinatePx (core/csv.h).
std::vector<MicroGpsImage> ReadMicroGpsDatabase(const std::string& path);
// ROOT/database.txt of a dataset root.
std::string MicroGpsDatabasePath(const std::string& root);
void WriteMicroGpsDatabase(const std::string& path, const std::vector<MicroGpsImage>& images);

// Image paths of a .test list (as written, relative to the list's folder).
std::vector<std::string> ReadTestList(const std::string& path);
void WriteTestList(const std::string& path, const std::vector<std::string>& images);

// Precomputed features. The reader validates N and D against the file size.
FeatureSet ReadMicroGpsFeatures(const std::string& path);
void WriteMicroGpsFeatures(const std::string& path, const FeatureSet& features);

struct ImportMicroGpsOptions {
  // Dataset root holding database.txt (and *.test lists).
  std::string root;
  // Output capture folder.
  std::string out;
  // Import the frames of this .test list (a test session) instead of database.txt.
  std::string test_list;
  // Ground millimetres per pixel (Micro-GPS: 30 px = 4.8 mm).
  double mm_per_px = 0.16;
  // Texture name to record.
  std::string texture = "unknown";
  // Hard-link images into the capture (copy when linking fails) instead of referencing them.
  bool link_images = true;

  bool Check() const;
};

// Writes a capture folder whose frames are the dataset's images; database poses become the
// frames' truth with truth_source "microgps-database". Throws UsageError, before any work, for
// bad options or an out that is the dataset root or its database.txt.
Capture ImportMicroGps(const ImportMicroGpsOptions& options);

struct ExportMicroGpsOptions {
  // Capture folder with poses (ground truth, or poses_csv below).
  std::string capture;
  // Optional poses.csv from mapping (read by ReadPoseTable) to use instead of the capture's truth.
  std::string poses_csv;
  // Optional test session capture to export as a .test list beside the database.
  std::string test_capture;
  // Output dataset root.
  std::string out;

  bool Check() const;
};

// Writes ROOT/database.txt with ROOT/database/* images, and ROOT/<test>/ + ROOT/<test>.test.
// Throws UsageError, before any work, for bad options or an out that is one of the inputs.
void ExportMicroGps(const ExportMicroGpsOptions& options);

}  // namespace mgps
