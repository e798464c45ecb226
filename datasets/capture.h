// The capture folder: what a camera recorded, with its calibration and optional ground truth.
//
//   CAPTURE_DIR/capture.json   name, texture, session, camera, optional geo anchor
//   CAPTURE_DIR/frames.csv     index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale[,occluded]
//   CAPTURE_DIR/<file>         the images (PNG, PGM, TIFF, JPEG; 8 or 16 bit gray)
// Ground truth is map_from_frame in map pixels (frame ideal pixel p lands at s R p + t); empty
// cells when unknown. docs/formats.md documents every field.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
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
};

// Reads capture.json and frames.csv. Throws FileError naming the file and line for a missing
// folder or file, malformed JSON or CSV, bad camera values, no frames, duplicate indices, or
// frame images that do not exist.
Capture ReadCapture(const std::string& dir);

// Writes capture.json and frames.csv atomically (images are written by the caller).
void WriteCapture(const Capture& capture);

}  // namespace mgps
