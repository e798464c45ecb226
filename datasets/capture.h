// The capture folder: what a camera recorded, with its calibration and optional ground truth.
//
//   CAPTURE_DIR/capture.json   name, texture, session, camera, optional geo anchor
//   CAPTURE_DIR/frames.csv     index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale[,occluded
//                              [,tilt_deg,...,occluder_fraction]]  (columns bound by header name)
//   CAPTURE_DIR/<file>         the images (PNG, PGM, TIFF, JPEG; 8 or 16 bit gray)
// Ground truth is map_from_frame in map pixels (frame ideal pixel p lands at s R p + t); empty
// cells when unknown. docs/formats.md documents every field.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/camera.h"
#include "core/rigid2.h"

namespace mgps {

using FrameId = int;

// Where the map frame sits on the Earth: map x axis azimuth (degrees clockwise from north) and
// the WGS84 position of the map origin.
struct GeoAnchor {
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  double height_m = 0.0;
  double azimuth_deg = 90.0;
};

// Why an anchor cannot be a place on the globe ("" when it can): every reader of one
// (capture.json, .mgpsdb, geo_anchor.txt) applies the same bounds: latitude within +-90 deg,
// longitude within +-360, height within +-1e7 m, azimuth within +-360 deg, all finite.
std::string GeoAnchorProblem(const GeoAnchor& anchor);

// Imaging conditions of a synthetic test frame (`mgps synth` hard-day conditions, synth.h), as
// recorded in frames.csv. NaN = not recorded (older files, other sources) or not applicable
// (e.g. the direction of a tilt of 0). docs/formats.md defines every column.
struct FrameConditions {
  static constexpr double kUnknown = std::numeric_limits<double>::quiet_NaN();
  // Tilt of the optical axis from the vertical, degrees, and the direction it leans towards
  // (degrees from the frame's x axis towards its y axis, ideal pixel axes).
  double tilt_deg = kUnknown;
  double tilt_dir_deg = kUnknown;
  // Off-centre cart light: brightness lost at the farthest frame corner (0 = none) and the
  // light's centre, frame pixels.
  double light = kUnknown;
  double light_x = kUnknown;
  double light_y = kUnknown;
  // Sun gradient: brightness difference end to end across the frame (0 = none) and the
  // direction it brightens towards (degrees, frame axes).
  double sun = kUnknown;
  double sun_dir_deg = kUnknown;
  // Soft shadow: darkening inside it (0 = none).
  double shadow = kUnknown;
  // Per-frame gain and gamma factors (1 = none; on top of the test day's exposure and gamma).
  double gain = kUnknown;
  double gamma = kUnknown;
  // Read-noise standard deviation of the frame, 8-bit levels.
  double noise_sigma = kUnknown;
  // Motion blur length and defocus disc radius, px (0 = only the camera's baseline effects).
  double motion_blur_px = kUnknown;
  double defocus_px = kUnknown;
  // JPEG quality the frame went through (0 = none; the file keeps its own format).
  double jpeg_quality = kUnknown;
  // Fraction of the frame under per-frame dirt and leaf occluders (part of `occluded`).
  double occluder_fraction = kUnknown;

  // True when any condition is recorded.
  bool Any() const;
};

// The frames.csv columns of FrameConditions, in file order (after `occluded`).
struct ConditionColumn {
  const char* name;
  double FrameConditions::*field;
};
const std::vector<ConditionColumn>& ConditionColumns();

struct FrameRecord {
  FrameId index = 0;
  // Image path relative to the capture folder.
  std::string file;
  int64_t timestamp_us = 0;
  // Ground truth (synthetic captures) or imported map poses; see CaptureInfo::truth_source.
  bool has_truth = false;
  Rigid2 truth_map_from_frame;
  // Scale of the frame relative to the nominal camera height (1 = nominal).
  double truth_scale = 1.0;
  // Fraction of the frame covered by occluders (synthetic test sessions), -1 if unknown.
  double occluded = -1.0;
  // Imaging conditions (synthetic hard-day test sessions); all unknown otherwise.
  FrameConditions conditions;

  // truth_map_from_frame with the frame's truth scale (meaningful only when has_truth).
  Sim2 TruthSimilarity() const { return Sim2(truth_scale, truth_map_from_frame.theta, truth_map_from_frame.t); }
};

struct CaptureInfo {
  std::string name;
  // Texture family or free text ("asphalt", "photo", "unknown").
  std::string texture = "unknown";
  // "database" (mapping sweep) or "test" (a later session over the same ground).
  std::string session = "database";
  // "synthetic" (exact), "microgps-database" (the Micro-GPS map poses), or "" (none).
  std::string truth_source;
  CameraModel camera;
  std::optional<GeoAnchor> geo_anchor;
};

struct Capture {
  // Folder the capture was read from (or will be written to).
  std::string dir;
  CaptureInfo info;
  std::vector<FrameRecord> frames;

  std::string ImagePath(const FrameRecord& frame) const;
  bool HasTruth() const;
  // The frames by index (pointers into `frames`: valid while it is not changed).
  std::unordered_map<FrameId, const FrameRecord*> FramesById() const;
};

// Reads capture.json and frames.csv. frames.csv columns are bound by the names of its header
// line (CsvTable, core/csv.h; a file without one is read in the order of the writer's columns);
// columns it does not know are ignored, the condition columns are optional. Throws FileError
// naming the file and line for a missing folder or file, malformed JSON or CSV, a header without
// index/file/timestamp_us or with only part of gt_x/gt_y/gt_theta, a row of the wrong width,
// NaN or infinite values, gt_x/gt_y beyond kMaxCoordinatePx, gt_scale outside (0, 100],
// occluded outside [0, 1], a negative or fractional index, bad camera values, no frames,
// duplicate indices, or frame images that do not exist (unless require_images is false: then
// a missing image is the reader's of that frame to report, as `mgps locate` does per frame).
Capture ReadCapture(const std::string& dir, bool require_images = true);

// The folder and its index files (capture.json, frames.csv): what a stage that reads a capture
// passes to RefuseOutputIsInput (core/binary_io.h) beside its other inputs. Empty dir: none.
std::vector<std::string> CaptureIndexFiles(const std::string& dir);

// True if dir already holds a capture (its frames.csv exists): `mgps synth` refuses to write
// over one without --force.
bool HoldsCapture(const std::string& dir);

// Writes capture.json and frames.csv atomically (images are written by the caller). The
// condition columns are written only when some frame has conditions recorded, so captures
// without them keep the 8-column layout.
void WriteCapture(const Capture& capture);

}  // namespace mgps
