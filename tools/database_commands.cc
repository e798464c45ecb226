#include "tools/commands.h"

#include <cstdio>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "database/pca.h"
#include "database/stages.h"
#include "datasets/capture.h"
#include "tools/command.h"

namespace mgps {

int PcaCommand(int argc, const char* const* argv) {
  PcaStageOptions o;
  std::string captures;
  ArgParser p("mgps pca --captures CAPTURE[,CAPTURE...] --out BASIS.pca [options]",
              "Trains a PCA basis on SIFT descriptors sampled from several captures (use the union\n"
              "of textures for a universal basis, paper Table 2). Stores the mean and the leading\n"
              "components; projections subtract the mean. `make -f scripts/basis.mk` regenerates\n"
              "the universal basis shipped in database/data/universal.pca.");
  p.AddRequired("captures", &captures, "comma-separated capture folders");
  p.AddRequired("out", &o.out, "output .pca file");
  p.Add("frames-per-capture", &o.frames_per_capture, "frames sampled per capture (0 = all)");
  p.Add("features-per-frame", &o.features_per_frame, "descriptors sampled per frame (0 = all)");
  p.Add("components", &o.components, "components stored (0 = all 128)");
  p.Add("seed", &o.seed, "sampling seed");
  p.Add("threads", &o.threads, "threads over frames (0 = all)");
  AddSiftFlags(&p, &o.sift);
  if (!p.Parse(argc, argv)) return 0;
  o.captures = SplitCommaList(captures);
  if (!o.Check()) throw UsageError("pca: invalid options (see message above)");
  LogHeading("pca over " + std::to_string(o.captures.size()) + " captures");
  const PcaStageSummary s = RunPcaStage(o, ConsoleProgress());
  LogSummary("pca: " + std::to_string(s.samples) + " descriptors from " + std::to_string(s.frames) +
             " frames, variance kept by 8 / 16 dims " + FormatFixed(100 * s.variance_8, 1) + "% / " +
             FormatFixed(100 * s.variance_16, 1) + "% -> " + o.out);
  return 0;
}

int BuildDbCommand(int argc, const char* const* argv) {
  BuildDbStageOptions o;
  ArgParser p("mgps build-db (--capture CAPTURE_DIR --work WORK_DIR | --microgps DATASET_DIR --out MAP.mgpsdb) [options]",
              "Builds the localization database: a seeded random sample of the SIFT features of each\n"
              "map image (as many as --bytes-per-image holds, or --features-per-image), projected to\n"
              "--dims PCA dimensions, stored (--encoding) with its map pose, split into --scale-groups\n"
              "groups at scale quantiles; then flags the features of patterns the map holds twice\n"
              "(--check-repeats). Capture poses come from WORK_DIR/poses.csv (mapping) or, with\n"
              "--poses truth, the capture's ground truth; Micro-GPS poses from its database.txt.\n"
              "Features in WORK_DIR/features are reused. With --shard-m S the map is cut into square\n"
              "ground tiles of S metres that overlap by one frame's footprint (--shard-overlap-frames),\n"
              "one .mgpsdb each in OUT_STEM.tiles/, listed by a manifest (--out, default\n"
              "WORK_DIR/map.mgpsshards, with a readable copy OUT_STEM.txt); `mgps locate --db MANIFEST\n"
              "--prior ...` then searches only the tiles near a prior.");
  AddMapFlags(&p, &o);
  p.Add("out", &o.out, "output .mgpsdb (default WORK_DIR/map.mgpsdb), or with --shard-m the manifest (default WORK_DIR/map.mgpsshards)");
  p.Add("basis", &o.basis, "PCA basis .pca (default: the universal basis)");
  p.Add("mm-per-px", &o.mm_per_px, "Micro-GPS ground mm per pixel");
  p.Add("dims", &o.db.dims, "PCA dimensions, 1 to 128 and at most the basis's components (the paper: 8 or 16)");
  p.Add("features-per-image", &o.db.features_per_image, "features sampled per map image (0 = as many as --bytes-per-image holds)");
  p.Add("bytes-per-image", &o.db.bytes_per_image, "storage budget per map image that sets the feature count");
  p.Add("sampling", &o.db.sampling, "random (the paper), strongest (by response, spread) or persistent (redetected by overlapping images first)");
  p.Add("scale-groups", &o.db.scale_groups, "scale groups (one kd-tree each)");
  p.Add("encoding", &o.db.encoding, "descriptor storage: float32 or uint8");
  p.Add("seed", &o.db.seed, "sampling seed");
  p.Add("threads", &o.db.threads, "threads over map images (0 = all)");
  p.Add("reuse-features", &o.reuse_features,
        "reuse WORK_DIR/features (--no-reuse-features: extract them here, with this build-db's SIFT flags)");
  p.Add("check-repeats", &o.check_repeats,
        "flag features of patterns the map holds twice (each map image localized without its own footprint)");
  p.Add("shard-m", &o.shards.shard_m, "split the map into square ground tiles of this many metres (0 = one database)");
  p.Add("shard-overlap-frames", &o.shards.overlap_frames, "tiles overlap by this many frame diagonals (half on each side of a border)");
  AddSiftFlags(&p, &o.db.sift);
  if (!ParseStageFlags(&p, argc, argv, o, "build-db")) return 0;
  LogHeading("build-db from " + (o.capture.empty() ? o.microgps : o.capture));
  const BuildDbStageSummary s = RunBuildDbStage(o, ConsoleProgress());
  const double kb = s.file_bytes / 1024.0;
  LogSummary("build-db: " + std::to_string(s.images) + " images, " + std::to_string(s.features) +
             " features (" + std::to_string(s.reused_feature_files) + " feature files reused), " +
             FormatFixed(kb, 1) + " KiB = " + FormatFixed(kb / std::max<size_t>(s.images, 1), 2) + " KiB per image, " +
             (s.area_m2 > 0 ? FormatFixed(kb / s.area_m2, 1) + " KiB per m^2 (" + FormatFixed(s.area_m2, 3) + " m^2)"
                            : std::string("area unknown")) +
             ", " + FormatDuration(s.seconds) +
             (o.check_repeats ? ", " + std::to_string(s.repeats.images_repeated) + " images show a pattern the map holds twice (" +
                                    std::to_string(s.repeats.features_repeated) + " features flagged)"
                              : std::string()) +
             (s.tiles ? ", split into " + std::to_string(s.tiles) + " tiles of " + FormatFixed(o.shards.shard_m, 2) + " m (" +
                            std::to_string(s.tile_features) + " features stored with the overlap)"
                      : std::string()) +
             " -> " + s.out);
  return 0;
}

namespace {

// `mgps locate` and `mgps track` share their flags, stage and summary.
int LocateOrTrack(int argc, const char* const* argv, bool track) {
  LocateStageOptions o;
  o.track = track;
  LocateOptions& l = o.locate;
  const std::string usage = track
      ? "mgps track --db (MAP.mgpsdb | MANIFEST) (--list SEQ.test | --capture DIR) --out RESULTS.csv [options]"
      : "mgps locate --db (MAP.mgpsdb | MANIFEST [--prior LAT,LON | --prior-map X,Y | --priors CSV]) (--image FILE | --list SEQ.test | --capture DIR) --out RESULTS.csv [options]";
  const std::string about = track
      ? "Tracks a sequence of frames through the map, in order: each frame is localized near\n"
        "where the last two poses predict it (the map features within --search-radius-px of\n"
        "the predicted centre, the verdict of mgps locate, within --gate-px / --gate-deg of\n"
        "the prediction), again on the frame deblurred along the predicted motion; when that\n"
        "fails, globally as mgps locate; when that fails too the frame is lost and the next\n"
        "one starts global. results.csv has locate's columns and\n"
        "a last column mode: tracked, global or lost, so mgps eval and report read it."
      : "Localizes each query frame in the map with no initial guess: SIFT, PCA projection,\n"
        "nearest neighbours in the feature's scale groups, votes for the frame centre on a\n"
        "grid per frame scale hypothesis (camera height), similarity RANSAC on each peak's\n"
        "matches with a bounded perspective refit (camera tilt). The pose is the frame's\n"
        "rigid pose in the map, with the estimated scale beside it. A query that cannot be\n"
        "localized is reported as such (empty pose). Paths in a .test list are relative to\n"
        "the list's folder. With a capture that has ground truth, errors are added and the\n"
        "summary counts correct / wrong verdicts. Queries are extracted with the SIFT\n"
        "settings the database records; a SIFT flag that differs from them is refused.\n"
        "A sharded map (--db the manifest of build-db --shard-m) is searched in the tiles within\n"
        "--prior-radius-m of the prior (--prior LAT,LON needs a georeferenced map; --prior-map\n"
        "X,Y in map px; --priors a CSV per query), each tile set loaded once and cached\n"
        "(--shard-cache); without a prior every tile is searched, and the summary says so. The\n"
        "verdict's chance model uses the ground area actually searched.";
  const std::string failures =
      "\nA frame that cannot be read, or whose size is not the camera's (or the map's frames')\n"
      "or is too small for SIFT, is written as not localized with the reason (\"unreadable\n"
      "image: ...\", \"refused image: ...\") and the others go on. Exit code: 0 all frames\n"
      "tried, 3 results written but some frames failed, 1 bad input that stopped the stage,\n"
      "2 bad options.";
  ArgParser p(usage, about + failures);
  p.AddRequired("db", &o.db, "the .mgpsdb database, or the manifest of a sharded map (build-db --shard-m)");
  p.Add("image", &o.image, "one query image");
  p.Add("list", &o.list, "a .test list of query images");
  p.Add("capture", &o.capture, "a test capture (its camera undistorts the queries)");
  p.Add("camera", &o.camera_from, "undistort --image/--list queries with this capture's camera");
  p.Add("out", &o.out, "results CSV (default stdout)");
  p.Add("format", &o.format, "csv (results.csv) or tum (the localized poses as a TUM trajectory for evo)");
  p.Add("debug-dir", &o.debug_dir, "write voting heat maps here");
  p.Add("debug-max", &o.debug_max, "heat maps for at most this many queries");
  p.Add("threads", &o.threads, "threads over queries (0 = all)");
  p.Add("prior", &o.prior, "sharded map: LAT,LON (degrees) near which every query lies");
  p.Add("prior-map", &o.prior_map, "sharded map: X,Y (map px) near which every query lies");
  p.Add("priors", &o.priors, "sharded map: CSV of image and x_px,y_px or lat,lon per query (others: every tile)");
  p.Add("prior-radius-m", &o.prior_radius_m,
        track ? "sharded map: search the tiles within this many metres of the track's last pose (before it: of the prior)"
              : "sharded map: search the tiles within this many metres of the prior");
  p.Add("shard-cache", &o.shard_cache.max_searches, "sharded map: tile sets (with their kd-trees) kept between queries");
  p.Add("kdtree-leaf-size", &l.search.kdtree_leaf_size, "points per leaf (bucket) of the kd-tree of each scale group");
  p.Add("search-leaves", &l.search.leaves,
        "leaves the search scans per query feature and scale group (0 = exact; a bound makes the cost independent of the map size)");
  p.Add("neighbours", &l.search.neighbours, "map features matched per query feature (nearest first)");
  p.Add("scale-margin", &l.search.scale_margin, "also search the next scale group within this relative margin");
  p.Add("max-scale-change", &l.vote.max_scale_change, "largest relative frame scale change from the map's (0 = rigid)");
  p.Add("scale-step", &l.vote.scale_step, "spacing of the voting scale hypotheses (relative)");
  p.Add("max-scale-ratio-error", &l.vote.max_scale_ratio_error, "a match's SIFT scale ratio vs the frame scale, relative");
  p.Add("max-perspective", &l.verify.max_perspective, "perspective refit: largest centre-to-corner scale change (0 = off)");
  p.Add("cell-px", &l.vote.cell_px, "voting cell, px");
  p.Add("candidate-peaks", &l.vote.candidate_peaks, "vote peaks verified by RANSAC");
  p.Add("early-stop-ratio", &l.verify.early_stop_ratio,
        "once localized, skip a peak whose inlier bound (its matches in one window of the angle tolerance) is at most 1/this of the winner's inliers (0 = verify every peak)");
  p.Add("peak-neighbourhood", &l.vote.peak_neighbourhood, "cells around a peak given to RANSAC");
  p.Add("ransac-threshold", &l.verify.ransac_threshold_px, "RANSAC inlier threshold, px");
  p.Add("ransac-iterations", &l.verify.ransac_iterations, "RANSAC hypotheses");
  p.Add("max-angle-error-deg", &l.verify.max_angle_error_deg, "inlier orientation tolerance, degrees");
  p.Add("min-inliers", &l.verdict.min_inliers, "verdict: minimum inliers");
  p.Add("max-rms", &l.verdict.max_rms_px, "verdict: maximum inlier RMS, px");
  p.Add("min-distinctness", &l.verdict.min_distinctness, "verdict: inliers / a chance competitor's inliers at least");
  p.Add("min-own-distinctness", &l.verdict.min_own_distinctness, "verdict: own inliers / a supported competitor's own inliers at least");
  p.Add("max-log10-split", &l.verdict.max_log10_split, "verdict: log10 chance of so lopsided a split on a repeated ground");
  p.Add("max-log10-nfa", &l.verdict.max_log10_nfa, "verdict: log10 expected chance hypotheses at most");
  p.Add("deblur-px", &l.retry.deblur_px, "a frame that fails is deconvolved for a motion blur this long (px) and located again (0 = off)");
  p.Add("deblur-long-px", &l.retry.deblur_long_px,
        "a frame no --deblur-px attempt localizes is tried again for a blur this long (px; 0 = off)");
  p.Add("deblur-directions", &l.retry.deblur_directions, "blur directions tried in turn, evenly over 180 deg");
  p.Add("deblur-nsr", &l.retry.deblur_nsr, "Wiener noise-to-signal ratio of the deconvolution");
  p.Add("deblur-soft-nsr", &l.retry.soft_nsr,
        "a frame those attempts miss is tried again for both lengths at this gentler noise-to-signal ratio (0 = off)");
  p.Add("deblur-soft-directions", &l.retry.soft_directions, "blur directions of the --deblur-soft-nsr round");
  p.Add("retry-max-features", &l.retry.max_features,
        "a frame that fails, where the map's --max-features caps the query, is tried again keeping up to this many, filled at a lower contrast when it has fewer (0 = the cap)");
  p.Add("seed", &l.seed, "RANSAC seed");
  p.Add("query-adaptive-fill", &l.query_adaptive_fill,
        "adaptive contrast on a query: fill to this multiple of the trigger count at least (0 = the map's)");
  p.Add("query-min-contrast-threshold", &l.query_min_contrast_threshold,
        "adaptive contrast on a query: down to this threshold at the lowest (0 = the map's)");
  AddSiftFlags(&p, &l.sift);
  if (track) {
    AddTrackFlags(&p, &o.tracking);
    p.Add("odometry", &o.odometry,
          "wheel odometry CSV: timestamp_us,dx_mm,dy_mm,dtheta_rad per frame (motion since the previous frame)");
  }
  if (!p.Parse(argc, argv)) return 0;
  for (const std::string& flag : SiftFlagNames()) o.sift_given |= p.WasSet(flag);
  if (!o.Check()) throw UsageError("locate: invalid options (see message above)");
  LogHeading((track ? "track in " : "locate in ") + o.db);
  const LocateStageSummary s = RunLocateStage(o, ConsoleProgress());
  const LocateTimings& t = s.mean;
  std::string line = std::string(track ? "track: " : "locate: ") + std::to_string(s.localized) + " of " +
                     std::to_string(s.queries) + " localized (" +
                     FormatPercent(s.localized, s.queries, 1) + ")";
  if (track)
    line += ": " + std::to_string(s.tracked) + " tracked (" + std::to_string(s.tracked_on_window) + " on a window), " +
            std::to_string(s.localized - s.tracked) + " global, " + std::to_string(s.queries - s.localized) + " lost";
  if (s.has_truth)
    line += ", correct " + std::to_string(s.correct) + " (" +
            FormatPercent(s.correct, s.queries, 1) + "), wrong localized " +
            std::to_string(s.wrong_localized) + ", median error " + FormatFixed(s.median_error_px, 2) + " px";
  line += "; db load " + FormatFixed(s.load_seconds * 1e3, 0) + " ms + index " + FormatFixed(s.index_seconds * 1e3, 0) +
          " ms; per query ms: features " + FormatFixed(t.features * 1e3, 1) + ", projection " +
          FormatFixed(t.projection * 1e3, 2) + ", search " + FormatFixed(t.search * 1e3, 1) + ", voting " +
          FormatFixed(t.voting * 1e3, 2) + ", ransac " + FormatFixed(t.ransac * 1e3, 2) + ", total " + FormatFixed(t.total * 1e3, 1) +
          "; wall " + FormatFixed(s.wall_seconds * 1e3 / std::max<size_t>(s.queries, 1), 1) + " ms/query; db " +
          FormatFixed(s.db_bytes_per_image / 1024.0, 2) + " KiB per map image; peak RSS " +
          FormatFixed(s.peak_rss_bytes / 1048576.0, 1) + " MiB";
  if (s.sharded) {
    line += "; " + std::to_string(s.shards.tiles) + " tiles: ";
    if (s.shards.queries_with_prior)
      line += std::to_string(s.shards.queries_with_prior) + " queries searched within " + FormatFixed(o.prior_radius_m, 1) +
              " m of their prior" + (s.shards.queries_all_tiles ? ", " : "");
    if (s.shards.queries_all_tiles)
      line += std::to_string(s.shards.queries_all_tiles) + " queries searched all tiles (no prior)";
    line += ", " + FormatFixed(s.shards.mean_tiles_searched, 2) + " tiles and " + FormatFixed(s.shards.mean_area_searched_m2, 2) +
            " m^2 searched per query, " + std::to_string(s.shards.searches_built) + " tile sets built (" +
            std::to_string(s.shards.tile_loads) + " tile loads)";
  }
  if (s.failed)
    line += "; " + std::to_string(s.failed) + " frames failed (unreadable or refused images: see the reason column)";
  LogSummary(line + (o.out.empty() ? "" : " -> " + o.out));
  return s.failed ? kLocateSomeFramesFailed : 0;
}

}  // namespace

int LocateCommand(int argc, const char* const* argv) { return LocateOrTrack(argc, argv, false); }
int TrackCommand(int argc, const char* const* argv) { return LocateOrTrack(argc, argv, true); }

}  // namespace mgps
