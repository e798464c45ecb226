// results.csv: one row per query of `mgps locate` or `mgps track`, written by the locate stage
// (stages.h) and read by `mgps eval` (eval/eval_stage.h). One writer and one reader, here.
//
// Columns: image, localized (0/1), x_px, y_px, theta, scale (map_from_frame, map px, radians;
// empty when not localized), x_mm, y_mm, lat, lon, heading_deg (the pose in mm and on the globe;
// lat/lon/heading only when the map has a geo anchor), features, matches, peak_votes,
// second_peak_votes, inliers, second_inliers, rms_px, confidence, log10_nfa, reason (why not
// localized), deblur_deg (the motion blur removed before the pose was found; empty when none),
// t_features_ms ... t_total_ms (LocateTimings); with truth err_px, err_deg, correct;
// in track mode mode (tracked, global, lost). docs/formats.md describes each.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/pose_error.h"
#include "database/localizer.h"
#include "datasets/capture.h"

namespace mgps {

struct ResultRow {
  // The image as given in the list or capture (paths in a .test list relative to its folder).
  std::string image;
  // The verdict, pose, figures and timings (seconds; the file holds milliseconds). The reader
  // fills what the file has (perspective is not stored).
  LocateResult locate;
  // With truth: the error of a localized pose (nullopt when not localized) and the paper's test.
  std::optional<PoseError> error;
  bool correct = false;
  // Track mode: "tracked", "global" or "lost" (empty otherwise).
  std::string mode;
};

// What the writer puts around the localizer's columns.
struct ResultsLayout {
  // Map mm per px (x_mm, y_mm) and the map's place on the globe (lat, lon, heading_deg).
  double mm_per_px = 0;
  std::optional<GeoAnchor> geo_anchor;
  // The err_px, err_deg, correct columns.
  bool truth = false;
  // The mode column.
  bool mode = false;
};

// The file's text (written atomically by the caller, or printed).
std::string ResultsCsvText(const std::vector<ResultRow>& rows, const ResultsLayout& layout);

// Needs at least the columns image, localized, x_px, y_px, theta (bound by header name, any
// order); the others are read when present. Throws FileError naming the file and line for a
// missing file or column, a row of the wrong width, localized other than 0 or 1, a non-finite
// number, a pose of a localized row beyond kMaxCoordinatePx, a negative time or count, or no rows.
std::vector<ResultRow> ReadResultsCsv(const std::string& path);

}  // namespace mgps
