// The stage drivers of the database module, callable from tests without a process:
// `mgps pca` (pca.h RunPcaStage), `mgps build-db` and `mgps locate`.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "core/options.h"
#include "core/progress.h"
#include "database/localizer.h"
#include "database/tracker.h"
#include "database/map_database.h"
#include "database/repeats.h"
#include "database/shards.h"

namespace mgps {

struct BuildDbStageOptions {
  // A capture folder (map images with frames.csv) ...
  std::string capture;
  // ... and its work folder (features/*.feat are reused; poses.csv; map.mgpsdb is written).
  std::string work;
  // Or a Micro-GPS dataset root (poses from its database.txt).
  std::string microgps;
  // Output file (default WORK/map.mgpsdb with --capture, WORK/map.mgpsshards with shards;
  // required with --microgps). With shards it is the manifest (shards.h), and the tiles'
  // databases go into OUT_STEM.tiles/ beside it.
  std::string out;
  // Capture poses: "truth" (capture ground truth) or a poses.csv path; empty = WORK/poses.csv.
  std::string poses;
  // PCA basis file (empty = the universal basis shipped with mgps).
  std::string basis;
  // Ground mm per pixel of a Micro-GPS dataset (its 30 px = 4.8 mm).
  double mm_per_px = 0.16;
  BuildDbOptions db;
  // Reuse WORK/features/*.feat (their settings.txt must record db.sift); false extracts the map
  // images' features here with db.sift, so that a database can use other SIFT settings than
  // the mapping (e.g. the fast profile of docs/database.md) from the same work folder.
  bool reuse_features = true;
  // Flag the features of patterns the map holds twice (repeats.h), so that locate does not
  // count them as evidence. Costs about one localization per map image.
  bool check_repeats = true;
  RepeatCheckOptions repeats;
  // Split the map into square ground tiles (shards.shard_m > 0): a manifest and one database
  // per tile. The repeat check runs on the whole map first.
  ShardOptions shards;

  bool Check() const;
};

struct BuildDbStageSummary {
  std::string out;
  size_t images = 0;
  size_t features = 0;
  size_t reused_feature_files = 0;
  size_t file_bytes = 0;
  double area_m2 = 0;
  double seconds = 0;
  // The repeat check (when run).
  RepeatCheckSummary repeats;
  // With shards: the tiles written and the features they hold (the overlap counted in each).
  size_t tiles = 0;
  size_t tile_features = 0;
};

// Builds and writes the database. Throws FileError / UsageError with a clear message (e.g. no
// poses.csv yet: suggests --poses truth; an output that is one of the inputs, e.g. --out the
// poses.csv, before any work).
// progress: loop "images" while building, "repeat check" while checking repeats.
BuildDbStageSummary RunBuildDbStage(const BuildDbStageOptions& options, const StageProgress& progress = {});

struct LocateStageOptions {
  // The .mgpsdb file, or the manifest of a sharded map (shards.h; told apart by its magic).
  std::string db;
  // A sharded map: search only the tiles within prior_radius_m of a prior, given as
  // "LAT,LON" (degrees; the map needs a geo anchor) or "X,Y" (map px), the same for every query,
  // or per query in a CSV with columns image (as the list or capture names it) and either
  // x_px, y_px or lat, lon (a query without a row searches every tile). No prior: every tile.
  std::string prior;
  std::string prior_map;
  std::string priors;
  // Radius around the prior, metres.
  double prior_radius_m = 5.0;
  // Searches (tile sets with their kd-trees) kept between queries.
  ShardCacheOptions shard_cache;
  // Queries: one image, a .test list (paths relative to the list's folder), or a capture.
  std::string image;
  std::string list;
  std::string capture;
  // For --image / --list: undistort with the camera of this capture folder (default: none).
  std::string camera_from;
  // Results CSV (empty = stdout).
  std::string out;
  // "csv" (results.csv) or "tum" (the localized poses as a TUM trajectory: datasets/trajectory.h;
  // times from the capture's timestamps, else the query's index in seconds).
  std::string format = "csv";
  // Write voting heat maps of the first debug_max queries here (empty = none).
  std::string debug_dir;
  int debug_max = 10;
  // Threads over queries (0 = all).
  int threads = 0;
  // SIFT settings were given explicitly (flags): they must equal the database's, which are used
  // otherwise (a database of version 1 records none: then locate.sift is used as it is).
  bool sift_given = false;
  LocateOptions locate;
  // Track the queries as one sequence, in order (tracker.h; `mgps track`): one at a time, and
  // results.csv gets a last column `mode` (tracked, global, lost).
  bool track = false;
  TrackOptions tracking;
  // Track mode: wheel odometry, a CSV with columns timestamp_us, dx_mm, dy_mm, dtheta_rad: how
  // the frame centre moved since the previous frame, in the previous frame's axes (x right,
  // y down), and how the heading turned; rows by the capture's timestamps (empty = none).
  std::string odometry;

  bool Check() const;
};

// The search of a sharded map: its tiles; queries searched near a prior and over every tile; the
// tiles and ground area (m^2) searched per query (means over the queries tried); tile loads and
// searches (tile sets) built, with the cache.
struct ShardSearchSummary {
  size_t tiles = 0;
  size_t queries_with_prior = 0;
  size_t queries_all_tiles = 0;
  double mean_tiles_searched = 0;
  double mean_area_searched_m2 = 0;
  size_t tile_loads = 0;
  size_t searches_built = 0;

  // Counts one query's search (sums until Finish).
  void Add(bool with_prior, size_t tiles_searched, double area_m2);
  // After the Add of each of `queries` queries (one that was not searched adds nothing): the
  // queries over every tile, and the sums turned into means.
  void Finish(size_t queries);
};

struct LocateStageSummary {
  size_t queries = 0;
  size_t localized = 0;
  // Of those, tracked (track mode), and of those tracked on a window of the frame.
  size_t tracked = 0;
  size_t tracked_on_window = 0;
  // Frames that could not be tried: unreadable images (missing, corrupt) and images refused as
  // queries (another size than the frames, too large, too small). Their rows say "not
  // localized" with the reason ("unreadable image: ...", "refused image: ..."); `mgps locate`
  // then exits with kLocateSomeFramesFailed.
  size_t failed = 0;
  // Against ground truth (capture queries with truth): correct by CorrectPoseThresholds.
  bool has_truth = false;
  size_t correct = 0;
  size_t wrong_localized = 0;
  double median_error_px = 0;
  // Mean seconds per query and step.
  LocateTimings mean;
  double load_seconds = 0;
  double index_seconds = 0;
  double wall_seconds = 0;
  // The database file's bytes per map image, and the process's peak resident memory after the
  // queries (getrusage), bytes.
  double db_bytes_per_image = 0;
  double peak_rss_bytes = 0;
  // A sharded map (then `shards` holds its search's figures).
  bool sharded = false;
  ShardSearchSummary shards;
};

// Binds the flags of the tracker's options (`mgps track`, `mgps simulate-path`): --search-radius-px,
// --max-query-features, --gate-px, --gate-deg, --global-fallback, --max-coast-frames,
// --deblur-along-motion, --deblur-defocus-sigma-px.
void AddTrackFlags(ArgParser* parser, TrackOptions* options);

// The exit code of `mgps locate` when the results were written but some frames failed (1 is
// bad input that stopped the stage, 2 bad options).
constexpr int kLocateSomeFramesFailed = 3;

// The odometry CSV of LocateStageOptions::odometry as last_from_this per timestamp, for frames of
// the given size at mm_per_px. Throws FileError("FILE:LINE", ...) for a bad row or a repeated
// timestamp.
std::map<int64_t, Rigid2> ReadOdometry(const std::string& path, double mm_per_px, int width, int height);

// Localizes the queries and writes the results CSV. Throws UsageError, before any work, when
// --out is one of the inputs (the database, the query image or list, the priors, a capture's
// index files), or for a prior with a single .mgpsdb. With a manifest (shards.h) each query
// searches the tiles near its prior, or all tiles; the summary says which (sharded fields).
// A frame that cannot be read or is refused as a query does not stop the others: its row is
// written as not localized with the reason, and summary.failed counts it (a warning names it).
// progress: loop "queries".
LocateStageSummary RunLocateStage(const LocateStageOptions& options, const StageProgress& progress = {});

}  // namespace mgps
