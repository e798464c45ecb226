// Repeats of the map itself: ground patterns the map holds twice (pavers, tiles, lane paint, a
// tileable scan). A query that sees only such a pattern has no evidence of where it is, and a
// sparse database may hold the pattern's features at one of its copies only, so the query
// alone cannot tell. The map can: each map image, localized with all its features against the
// database without the features inside its own footprint, finds the other copies of what it
// shows. The database features that such a self-localization verifies are flagged repeated,
// and the localizer's verdict does not count them as evidence (localizer.h, Decide).
#pragma once

#include <vector>

#include "core/progress.h"
#include "database/localizer.h"
#include "database/map_database.h"

namespace mgps {

struct RepeatCheckOptions {
  // The localizer that probes (its verdict decides what is a repeat).
  LocateOptions locate;
  // Database features this far outside a map image's footprint (frame px) are still left out
  // of its own probe (tilt and pose error at the footprint's edge).
  double margin_px = 32.0;
  // Threads over map images (0 = all).
  int threads = 0;

  bool Check() const;
};

struct RepeatCheckSummary {
  // Map images whose pattern the map holds elsewhere too.
  size_t images_repeated = 0;
  // Database features flagged repeated.
  size_t features_repeated = 0;
};

// Sets db->repeated (one flag per feature). `load` gives map image i's full features (those
// the database was sampled from), db->images[i] its pose. Deterministic for the options.
RepeatCheckSummary MarkRepeats(MapDatabase* db, const FeatureLoader& load, const RepeatCheckOptions& options,
                               const ProgressCallback& progress = nullptr);

}  // namespace mgps
