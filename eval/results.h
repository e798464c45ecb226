// Reading `mgps locate` results CSV files (one row per query), by column name, so that added
// columns never break the evaluation.
#pragma once

#include <string>
#include <vector>

#include "core/csv.h"  // SplitCsvLine
#include "core/rigid2.h"

namespace mgps {

// Milliseconds of each localization step, in the order of the CSV's t_*_ms columns.
struct StepTimes {
  double features = 0, projection = 0, search = 0, voting = 0, ransac = 0, total = 0;
};

struct QueryOutcome {
  // The image path as the locate stage printed it.
  std::string image;
  bool localized = false;
  // Meaningful only when localized.
  Rigid2 map_from_frame;
  int inliers = 0;
  double confidence = 0;
  std::string reason;
  StepTimes times_ms;
};

// Needs at least the columns image, localized, x_px, y_px, theta (bound by header name, any
// order); t_*_ms, inliers, confidence and reason are read when present. Throws FileError naming
// the file and line for a missing column, a row of the wrong width, localized other than 0 or 1,
// a non-finite number, a pose of a localized row beyond kMaxCoordinatePx, a negative time or
// inlier count, or no rows.
std::vector<QueryOutcome> ReadResultsCsv(const std::string& path);


}  // namespace mgps
