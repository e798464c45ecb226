#include "database/stages.h"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <map>
#include <sstream>


#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/pose_error.h"
#include "core/stats.h"
#include "database/results_file.h"
#include "datasets/capture.h"
#include "datasets/geo_anchor.h"
#include "datasets/trajectory.h"
#include "datasets/microgps.h"
#include "datasets/pose_table.h"
#include "datasets/work_dir.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;
// Failed frames named one by one on stderr, the rest counted.
constexpr size_t kMaxFailureWarnings = 20;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

}  // namespace

bool BuildDbStageOptions::Check() const {
  auto fail = [](const std::string& what) {
    std::cerr << "build-db: " << what << "\n";
    return false;
  };
  if (capture.empty() == microgps.empty()) return fail("give exactly one of --capture or --microgps");
  if (!capture.empty() && work.empty() && out.empty()) return fail("--capture needs --work (or --out)");
  if (!microgps.empty() && out.empty()) return fail("--microgps needs --out");
  if (!(mm_per_px > 0)) return fail("mm_per_px must be positive");
  if (check_repeats && !repeats.Check()) return false;
  if (!shards.Check()) return false;
  return db.Check();
}

void AddTrackFlags(ArgParser* p, TrackOptions* o) {
  p->Add("search-radius-px", &o->search_radius_px,
         "map features searched around the predicted centre, map px (0 = 3/4 of the frame diagonal)");
  p->Add("max-query-features", &o->max_query_features, "strongest query features the tracked search uses (0 = all)");
  p->Add("gate-px", &o->gate.px, "a tracked pose within this of the prediction, map px (0 = half the diagonal)");
  p->Add("gate-deg", &o->gate.deg, "... and within this many degrees");
  p->Add("global-fallback", &o->global_fallback, "localize globally when tracking fails");
  p->Add("max-coast-frames", &o->max_coast_frames, "lost frames in a row still predicted from the last pose");
  p->Add("deblur-along-motion", &o->deblur_along_motion,
         "a frame the tracked search fails is deconvolved along the predicted motion (--deblur-px) and tracked again");
  p->Add("deblur-defocus-sigma-px", &o->deblur_defocus_sigma_px,
         "... then for that motion blur with a defocus of this Gaussian sigma, px (0 = not)");
  p->Add("window-target-inliers", &o->window.target_inliers,
         "search first a window of the frame sized for this many inliers by the last frame's (0 = whole frames)");
  p->Add("min-window-share", &o->window.min_share, "... the window's share of the frame area at least");
  p->Add("min-window-side-px", &o->window.min_side_px, "... and its shorter side at least, px");
  p->Add("second-window-growth", &o->window.second_growth,
         "when the window fails, search one of this many times its area before the whole frame (0 = off)");
}

BuildDbStageSummary RunBuildDbStage(const BuildDbStageOptions& o, const StageProgress& stage_progress) {
  if (!o.Check()) throw UsageError("build-db: invalid options (see message above)");
  const ProgressCallback progress = stage_progress.Loop("images");
  const ProgressCallback repeat_progress = stage_progress.Loop("repeat check");
  const auto t0 = Clock::now();
  const std::string basis_path = o.basis.empty() ? UniversalBasisPath() : o.basis;
  const bool sharded = o.shards.shard_m > 0;
  const std::string out = !o.out.empty() ? o.out : sharded ? WorkDir(o.work).ShardManifest() : WorkDir(o.work).Database();
  const MapPosesSource poses_source = MapPosesSource::FromFlag(o.poses, o.work);
  {
    // Refused before any work: the output must not be one of the files this stage reads.
    std::vector<std::string> inputs = CaptureIndexFiles(o.capture);
    inputs.push_back(basis_path);
    inputs.push_back(poses_source.path);
    if (!o.work.empty()) inputs.push_back(WorkDir(o.work).FeatureSettings());
    if (!o.microgps.empty()) {
      inputs.push_back(o.microgps);
      inputs.push_back(MicroGpsDatabasePath(o.microgps));
    }
    RefuseOutputIsInput(out, inputs, "build-db");
  }
  const PcaBasis basis = ReadPcaBasis(basis_path);
  std::vector<DatabaseSource> sources;
  FeatureLoader loader;
  BuildDbStageSummary summary;
  std::atomic<size_t> reused{0};
  std::unique_ptr<FolderLock> features_lock;
  Capture capture;
  std::string root, source;
  int width = 0, height = 0;
  double mm_per_px = o.mm_per_px;
  std::optional<GeoAnchor> geo;
  std::string name, texture;
  if (!o.capture.empty()) {
    capture = ReadCapture(o.capture);
    width = capture.info.camera.width;
    height = capture.info.camera.height;
    mm_per_px = capture.info.camera.mm_per_px;
    geo = capture.info.geo_anchor;
    name = capture.info.name;
    texture = capture.info.texture;
    const std::string& poses = poses_source.path;
    std::vector<const FrameRecord*> frames;
    // One map: the largest component (0); the others have unrelated coordinates.
    size_t other_maps = 0;
    for (const MapFramePose& p : ReadMapPoses(capture, poses_source)) {
      if (p.component != 0) {
        ++other_maps;
        continue;
      }
      sources.push_back({p.frame->file, p.map_from_frame});
      frames.push_back(p.frame);
    }
    if (other_maps)
      LogWarning("build-db: " + std::to_string(other_maps) + " frames of " + poses +
                 " belong to smaller maps (components > 0) and are left out");
    if (poses_source.truth) {
      source = "truth (" + (capture.info.truth_source.empty() ? std::string("capture") : capture.info.truth_source) + ")";
    } else {
      // The file's name only: the same map built in another folder gives the same bytes.
      source = "poses " + fs::path(poses).filename().string();
      // A map from the mapping stages sits on the globe by `mgps georef` (its pixel frame is
      // not the capture's truth frame, so the capture's anchor does not apply).
      std::error_code ec;
      if (!o.work.empty() && fs::weakly_canonical(fs::path(poses).parent_path(), ec) == fs::weakly_canonical(o.work, ec)) {
        const bool capture_anchor = geo.has_value();
        geo = ReadGeoAnchor(WorkDir(o.work).GeoAnchor());
        if (geo)
          LogInfo("build-db: geo anchor from " + WorkDir(o.work).GeoAnchor());
        else if (capture_anchor)
          LogWarning("build-db: the capture's geo anchor is for its truth poses, not for the mapped " + poses +
                     "; the map has none (run mgps georef)");
      }
    }
    if (sources.size() < capture.frames.size())
      LogWarning("build-db: " + std::to_string(capture.frames.size() - sources.size()) +
                 " frames have no pose and are left out");
    const std::string settings_text = FeatureSettingsText(o.db.sift, capture.info.camera);
    if (!o.work.empty() && o.reuse_features) {
      // Reused .feat files must have been made with this stage's SIFT settings, and no features
      // stage may be writing them meanwhile.
      features_lock = std::make_unique<FolderLock>(WorkDir(o.work).FeaturesDir(),
                                                   FolderLock::Mode::kShared, "build-db");
      const std::string settings = WorkDir(o.work).FeatureSettings();
      if (fs::exists(settings) && ReadFileBytes(settings) != settings_text)
        throw UsageError("build-db: " + settings + " records other SIFT settings or another camera than this build-db's (" +
                         DescribeSift(o.db.sift) + "); run `mgps features` again with these settings, or give build-db "
                         "the ones the features were made with");
    }
    const uint32_t tag = FeatureSettingsTag(settings_text);
    loader = [&, frames, tag](size_t i) {
      const FrameRecord& f = *frames[i];
      if (!o.work.empty() && o.reuse_features) {
        const std::string feat = WorkDir(o.work).Features(f);
        if (fs::exists(feat)) {
          ++reused;
          uint32_t file_tag = 0;
          FeatureSet features = ReadFeatures(feat, &file_tag);
          if (file_tag != 0 && file_tag != tag)
            throw FileError(feat, "made with other SIFT settings or another camera than settings.txt records "
                                  "(a mixed set of features): run `mgps features` again");
          return features;
        }
      }
      return ExtractFrameFeatures(capture.ImagePath(f), capture.info.camera, o.db.sift);
    };
  } else {
    root = o.microgps;
    const std::string list = MicroGpsDatabasePath(root);
    for (const MicroGpsImage& im : ReadMicroGpsDatabase(list)) sources.push_back({im.path, Sim2(im.map_from_frame)});
    source = "microgps database.txt";
    name = fs::path(root).lexically_normal().filename().string();
    if (name.empty()) name = fs::path(root).lexically_normal().parent_path().filename().string();
    if (!sources.empty()) {
      const cv::Mat first = ReadGrayImage((fs::path(root) / sources[0].path).string());
      width = first.cols;
      height = first.rows;
    }
    loader = [&](size_t i) {
      const std::string path = (fs::path(root) / sources[i].path).string();
      const cv::Mat image = ReadGrayImage(path);
      if (image.cols != width || image.rows != height)
        throw FileError(path, "image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                                  ", the first map image " + std::to_string(width) + "x" + std::to_string(height));
      const std::string problem = SiftImageProblem(image.cols, image.rows, o.db.sift);
      if (!problem.empty()) throw FileError(path, problem);
      return ExtractSift(image, o.db.sift);
    };
  }
  if (sources.empty()) throw FileError(o.capture.empty() ? o.microgps : o.capture, "no map images with poses");
  MapDatabase db;
  {
    SingleThreadedOpenCv cv_threads;
    db = BuildMapDatabase(sources, loader, basis, o.db, progress);
  }
  db.frame_width = width;
  db.frame_height = height;
  db.mm_per_px = mm_per_px;
  db.geo_anchor = geo;
  db.name = name;
  db.texture = texture;
  db.source = source;
  summary.reused_feature_files = reused;  // the build's loads (the repeat check loads again)
  if (o.check_repeats) {
    SingleThreadedOpenCv cv_threads;
    RepeatCheckOptions ro = o.repeats;
    ro.threads = o.db.threads;
    ro.locate.sift = o.db.sift;
    summary.repeats = MarkRepeats(&db, loader, ro, repeat_progress);
  }
  summary.out = out;
  if (sharded) {
    const ShardSplit split = SplitMapDatabase(db, o.shards);
    WriteShardedMap(out, split);
    summary.file_bytes = static_cast<size_t>(fs::file_size(out));
    for (const ShardTile& t : ReadShardManifest(out).tiles) {
      summary.file_bytes += static_cast<size_t>(fs::file_size(fs::path(out).parent_path() / t.file));
      summary.tile_features += t.features;
    }
    summary.tiles = split.tiles.size();
  } else {
    WriteMapDatabase(summary.out, db);
    summary.file_bytes = static_cast<size_t>(fs::file_size(summary.out));
  }
  summary.images = db.images.size();
  summary.features = db.features.size();
  summary.area_m2 = db.CoveredAreaM2();
  summary.seconds = Since(t0);
  return summary;
}

bool LocateStageOptions::Check() const {
  auto fail = [](const std::string& what) {
    std::cerr << "locate: " << what << "\n";
    return false;
  };
  if (db.empty()) return fail("--db is required");
  const int inputs = !image.empty() + !list.empty() + !capture.empty();
  if (inputs != 1) return fail("give exactly one of --image, --list or --capture");
  if (threads < 0) return fail("threads must be >= 0");
  if (debug_max < 0) return fail("debug_max must be >= 0");
  if (track && !image.empty()) return fail("track needs a sequence: --list or --capture");
  if (format != "csv" && format != "tum") return fail("format must be csv or tum");
  if (!odometry.empty() && (!track || capture.empty())) return fail("--odometry needs track mode and a --capture (its timestamps)");
  if (!prior.empty() + !prior_map.empty() + !priors.empty() > 1) return fail("give at most one of --prior, --prior-map or --priors");
  if (!(prior_radius_m > 0 && prior_radius_m <= 1e5)) return fail("prior radius must be in (0, 1e5] m");
  if (track && (!prior.empty() || !prior_map.empty() || !priors.empty())) return fail("track mode takes no prior (it predicts each frame)");
  return locate.Check() && tracking.Check() && shard_cache.Check();
}

std::map<int64_t, Rigid2> ReadOdometry(const std::string& path, double mm_per_px, int width, int height) {
  const CsvTable table = CsvTable::Read(path, "timestamp_us");
  table.Require({"timestamp_us", "dx_mm", "dy_mm", "dtheta_rad"}, "odometry");
  const Eigen::Vector2d c = FrameCentre(width, height);
  std::map<int64_t, Rigid2> out;
  for (const CsvRow& row : table.rows()) {
    const int64_t t = row.Integer("timestamp_us", std::numeric_limits<int64_t>::min(), std::numeric_limits<int64_t>::max());
    const double dx = row.Number("dx_mm"), dy = row.Number("dy_mm"), dtheta = row.Number("dtheta_rad");
    if (!(std::abs(dx) < 1e6 && std::abs(dy) < 1e6 && std::abs(dtheta) < 100))
      throw FileError(row.where(), "odometry step out of range (|dx|, |dy| < 1e6 mm, |dtheta| < 100 rad)");
    // The centre moves by d and the frame turns about it: p_last = R p_this + (c + d - R c).
    const Rigid2 turn(dtheta, 0.0, 0.0);
    const Eigen::Vector2d d(dx / mm_per_px, dy / mm_per_px);
    if (!out.emplace(t, Rigid2(dtheta, c + d - turn * c)).second)
      throw FileError(row.where(), "timestamp " + std::to_string(t) + " given twice");
  }
  return out;
}

namespace {

// One query of the locate stage.
struct Query {
  std::string shown;  // as given in the list / capture
  std::string path;   // to read
  const FrameRecord* frame = nullptr;
};

// The queries of a locate run and how to read them.
struct QuerySet {
  std::vector<Query> queries;
  Capture capture;         // of --capture
  Capture camera_capture;  // of --camera
  const CameraModel* camera = nullptr;
  int width = 0, height = 0;
};

// The localizer's settings with the SIFT settings the database records: queries are extracted
// as the map's features were, and a SIFT flag that differs from them is refused.
LocateOptions SettingsFromDatabase(const LocateStageOptions& o, const MapDatabase& db) {
  LocateOptions locate = o.locate;
  if (db.sift) {
    if (o.sift_given && !SameSiftSettings(o.locate.sift, *db.sift))
      throw UsageError("locate: the SIFT flags (" + DescribeSift(o.locate.sift) + ") differ from those " + o.db +
                       " was built with (" + DescribeSift(*db.sift) + "); leave them out, locate uses the database's");
    locate.sift = *db.sift;
  }
  return locate;
}

QuerySet ReadQueries(const LocateStageOptions& o, const MapDatabase& db, LocateStageSummary* summary) {
  QuerySet set;
  set.width = db.frame_width;
  set.height = db.frame_height;
  if (!o.camera_from.empty() && o.capture.empty()) {
    set.camera_capture = ReadCapture(o.camera_from);
    set.camera = &set.camera_capture.info.camera;
  }
  if (!o.image.empty()) {
    set.queries.push_back({o.image, o.image, nullptr});
  } else if (!o.list.empty()) {
    const fs::path dir = fs::path(o.list).parent_path();
    for (const std::string& p : ReadTestList(o.list)) set.queries.push_back({p, (dir / p).string(), nullptr});
  } else {
    // A missing frame is one bad frame (its row says so), not a bad capture.
    set.capture = ReadCapture(o.capture, /*require_images=*/false);
    set.camera = &set.capture.info.camera;
    set.width = set.camera->width;
    set.height = set.camera->height;
    if (std::abs(set.camera->mm_per_px - db.mm_per_px) > 1e-3 * db.mm_per_px)
      LogWarning("locate: the capture has " + FormatFixed(set.camera->mm_per_px, 4) + " mm/px, the map " +
                 FormatFixed(db.mm_per_px, 4) + ": feature scales will not match");
    for (const FrameRecord& f : set.capture.frames) set.queries.push_back({f.file, set.capture.ImagePath(f), &f});
    // The truth is comparable only with a map built in the truth's frame; a mapped map has its
    // own origin (mgps eval aligns the two).
    summary->has_truth = set.capture.HasTruth() && db.source.rfind("truth", 0) == 0;
    if (set.capture.HasTruth() && !summary->has_truth)
      LogInfo("locate: the map's poses are not the truth's frame; compare with the truth through mgps eval");
  }
  return set;
}

// Runs localize() for query i; a frame that cannot be read or is refused does not stop the
// batch: its row says why (reason) and failure[i] names it.
template <typename Fn>
void Attempt(size_t i, const QuerySet& set, std::vector<ResultRow>* rows, std::vector<std::string>* failure,
             const Fn& localize) {
  LocateResult& r = (*rows)[i].locate;
  try {
    localize();
  } catch (const QueryImageError& e) {
    r = LocateResult();
    r.reason = "refused image: " + e.problem();
    (*failure)[i] = e.what();
  } catch (const FileError& e) {
    r = LocateResult();
    r.reason = "unreadable image: " + e.problem();
    (*failure)[i] = e.what();
  } catch (const cv::Exception& e) {
    r = LocateResult();
    r.reason = std::string("unreadable image: OpenCV: ") + e.what();
    (*failure)[i] = set.queries[i].path + ": " + r.reason;
  }
}

// Every query on its own, in parallel; the first votes go to heat maps.
void LocateEach(const LocateStageOptions& o, const Localizer& localizer, const QuerySet& set,
                std::vector<ResultRow>* rows, std::vector<std::string>* failure, std::vector<VoteMap>* votes,
                const ProgressCallback& progress) {
  const SingleThreadedOpenCv cv_threads;
  ParallelForWithProgress(set.queries.size(), o.threads, progress, [&](size_t i) {
    Attempt(i, set, rows, failure, [&]() {
      VoteMap* heat_map = i < votes->size() ? &(*votes)[i] : nullptr;
      (*rows)[i].locate = localizer.LocateImage(set.queries[i].path, set.camera, heat_map);
    });
  });
}

// One sequence, in order: each frame predicted from the ones before (and the odometry), by the
// tracker tracker_for(i) gives for frame i (one for a single database; on a sharded map, one over
// the tiles near the track, which takes over the track's state when the tiles change).
void TrackSequence(const LocateStageOptions& o, const std::function<Tracker&(size_t)>& tracker_for,
                   const MapDatabase& db, const QuerySet& set, std::vector<ResultRow>* rows,
                   std::vector<std::string>* failure, LocateStageSummary* summary, const ProgressCallback& progress) {
  const std::map<int64_t, Rigid2> odometry = o.odometry.empty()
      ? std::map<int64_t, Rigid2>() : ReadOdometry(o.odometry, db.mm_per_px, set.width, set.height);
  for (size_t i = 0; i < set.queries.size(); ++i) {
    (*rows)[i].mode = TrackModeName(TrackMode::kLost);
    Attempt(i, set, rows, failure, [&]() {
      Tracker& tracker = tracker_for(i);
      const auto t_read = Clock::now();
      const cv::Mat image = tracker.localizer().ReadQueryImage(set.queries[i].path, set.camera);
      const double t_image = Since(t_read);
      const Rigid2* motion = nullptr;
      if (set.queries[i].frame) {
        auto it = odometry.find(set.queries[i].frame->timestamp_us);
        if (it != odometry.end()) motion = &it->second;
      }
      TrackResult r = tracker.TrackFrame(image, set.camera, motion);
      r.locate.timings.features += t_image;
      r.locate.timings.total += t_image;
      summary->tracked += r.mode == TrackMode::kTracked;
      summary->tracked_on_window += r.mode == TrackMode::kTracked && r.window_share < 1.0;
      (*rows)[i].mode = TrackModeName(r.mode);
      (*rows)[i].locate = std::move(r.locate);
    });
    if (progress) progress(i + 1, set.queries.size());
  }
}

// Names the failed frames (the first kMaxFailureWarnings) and counts them.
void ReportFailures(const std::vector<std::string>& failure, LocateStageSummary* summary) {
  for (const std::string& f : failure) {
    if (f.empty()) continue;
    if (++summary->failed <= kMaxFailureWarnings) LogWarning("locate: " + f);
  }
  if (summary->failed > kMaxFailureWarnings)
    LogWarning("locate: " + std::to_string(summary->failed - kMaxFailureWarnings) +
               " more frames failed (the reason column of the results says why)");
}

// The counts, mean timings and, against the truth, the error of every localized query.
void Tally(const QuerySet& set, std::vector<ResultRow>* rows, LocateStageSummary* summary) {
  const CorrectPoseThresholds correct;
  const Eigen::Vector2d centre = FrameCentre(set.width, set.height);
  std::vector<double> errors;
  for (size_t i = 0; i < rows->size(); ++i) {
    ResultRow& row = (*rows)[i];
    const LocateResult& r = row.locate;
    for (double LocateTimings::*step : kLocateSteps) summary->mean.*step += r.timings.*step;
    if (r.localized) ++summary->localized;
    if (!summary->has_truth) continue;
    const FrameRecord& f = *set.queries[i].frame;
    if (!(f.has_truth && r.localized)) continue;
    row.error = ComputePoseError(r.map_from_frame, f.TruthSimilarity(), centre);
    row.correct = correct.IsCorrect(*row.error);
    if (row.correct) {
      ++summary->correct;
      errors.push_back(row.error->px);
    } else {
      ++summary->wrong_localized;
    }
  }
  if (!rows->empty())
    for (double LocateTimings::*step : kLocateSteps) summary->mean.*step /= static_cast<double>(rows->size());
  summary->median_error_px = UpperMedian(std::move(errors));
}

// The localized poses as a TUM trajectory: times from the capture's timestamps, else the
// query's index in seconds.
std::string TumResults(const LocateStageOptions& o, const MapDatabase& db, const QuerySet& set,
                       const std::vector<ResultRow>& rows) {
  std::vector<TrajectoryPose> trajectory;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (!rows[i].locate.localized) continue;
    const double t = set.queries[i].frame ? set.queries[i].frame->timestamp_us * 1e-6 : static_cast<double>(i);
    trajectory.push_back(CameraPose(t, rows[i].locate.map_from_frame, set.width, set.height));
  }
  return TumText(trajectory, db.mm_per_px, (o.track ? "mgps track in " : "mgps locate in ") + o.db);
}

// A "A,B" pair of finite numbers (a --prior or --prior-map value); UsageError naming the flag.
Eigen::Vector2d ParsePair(const std::string& text, const std::string& flag) {
  const size_t comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument("no comma");
    size_t used_a = 0, used_b = 0;
    const std::string a = text.substr(0, comma), b = text.substr(comma + 1);
    const double x = std::stod(a, &used_a), y = std::stod(b, &used_b);
    if (used_a != a.size() || used_b != b.size() || !std::isfinite(x) || !std::isfinite(y))
      throw std::invalid_argument("not numbers");
    return Eigen::Vector2d(x, y);
  } catch (const std::exception&) {
    throw UsageError("locate: " + flag + " expects two numbers A,B, got '" + text + "'");
  }
}

// Map px of a latitude / longitude prior; UsageError when the map has no anchor.
Eigen::Vector2d PriorInMap(const ShardManifest& m, double lat, double lon, const std::string& where) {
  if (!m.geo_anchor)
    throw UsageError("locate: " + where + " gives latitude / longitude but the map has no geo anchor (run mgps georef, "
                     "or give the prior in map px)");
  if (!(std::abs(lat) <= 90 && std::abs(lon) <= 360)) throw UsageError("locate: " + where + ": latitude / longitude out of range");
  return MapGeoFrame(*m.geo_anchor, m.mm_per_px).MapPointOf(lat, lon);
}

// The prior of each query (map px), nullopt where it has none.
std::vector<std::optional<Eigen::Vector2d>> QueryPriors(const LocateStageOptions& o, const ShardManifest& m,
                                                        const QuerySet& set) {
  std::vector<std::optional<Eigen::Vector2d>> out(set.queries.size());
  std::optional<Eigen::Vector2d> common;
  if (!o.prior_map.empty()) {
    common = ParsePair(o.prior_map, "--prior-map");
    if (common->cwiseAbs().maxCoeff() > kMaxCoordinatePx) throw UsageError("locate: --prior-map beyond the map's range");
  }
  if (!o.prior.empty()) {
    const Eigen::Vector2d ll = ParsePair(o.prior, "--prior");
    common = PriorInMap(m, ll.x(), ll.y(), "--prior");
  }
  if (common) std::fill(out.begin(), out.end(), common);
  if (o.priors.empty()) return out;
  const CsvTable table = CsvTable::Read(o.priors);
  table.Require({"image"}, "priors");
  const bool map_px = table.Has("x_px") && table.Has("y_px");
  if (!map_px && !(table.Has("lat") && table.Has("lon")))
    throw FileError(o.priors, "priors need columns x_px, y_px (map px) or lat, lon");
  std::map<std::string, Eigen::Vector2d> by_image;
  for (const CsvRow& row : table.rows()) {
    const Eigen::Vector2d p = map_px ? Eigen::Vector2d(row.Coordinate("x_px"), row.Coordinate("y_px"))
                                     : PriorInMap(m, row.Number("lat"), row.Number("lon"), row.where());
    if (!by_image.emplace(row.Text("image"), p).second) row.Fail("image " + row.Text("image") + " given twice");
  }
  for (size_t i = 0; i < set.queries.size(); ++i) {
    auto it = by_image.find(set.queries[i].shown);
    if (it != by_image.end()) out[i] = it->second;
  }
  return out;
}

// Every query in the tiles near its prior (or in all tiles), in parallel.
void LocateInShards(const LocateStageOptions& o, ShardedMap* map, const QuerySet& set,
                    const std::vector<std::optional<Eigen::Vector2d>>& priors, std::vector<ResultRow>* rows,
                    std::vector<std::string>* failure, LocateStageSummary* summary, const ProgressCallback& progress) {
  const double radius_px = o.prior_radius_m * 1000.0 / map->manifest().mm_per_px;
  std::vector<size_t> tiles_searched(set.queries.size(), 0);
  std::vector<double> area(set.queries.size(), 0);
  const std::vector<int> all = map->AllTiles();
  const SingleThreadedOpenCv cv_threads;
  ParallelForWithProgress(set.queries.size(), o.threads, progress, [&](size_t i) {
    std::vector<int> tiles = priors[i] ? map->manifest().TilesNear(*priors[i], radius_px) : all;
    if (tiles.empty()) {
      (*rows)[i].locate.reason = "no map tile within " + FormatFixed(o.prior_radius_m, 1) + " m of the prior";
      return;
    }
    // Loading a tile can fail (a missing or corrupt file): that stops the stage, not a frame.
    const std::shared_ptr<const ShardSearch> search = map->Search(tiles);
    tiles_searched[i] = tiles.size();
    area[i] = search->area_m2;
    Attempt(i, set, rows, failure, [&]() {
      (*rows)[i].locate = search->localizer->LocateImage(set.queries[i].path, set.camera, nullptr);
    });
  });
  for (size_t i = 0; i < set.queries.size(); ++i) summary->shards.Add(priors[i].has_value(), tiles_searched[i], area[i]);
  summary->shards.Finish(set.queries.size());
}

// A sequence tracked over a sharded map: the tiles within the prior radius of the track's last
// pose (of the query's prior, or all tiles, while the track has none).
void TrackInShards(const LocateStageOptions& o, ShardedMap* map, const QuerySet& set,
                   const std::vector<std::optional<Eigen::Vector2d>>& priors, std::vector<ResultRow>* rows,
                   std::vector<std::string>* failure, LocateStageSummary* summary, const ProgressCallback& progress) {
  const double radius_px = o.prior_radius_m * 1000.0 / map->manifest().mm_per_px;
  const std::vector<int> all = map->AllTiles();
  const Eigen::Vector2d centre = FrameCentre(set.width, set.height);
  std::shared_ptr<const ShardSearch> search;
  std::unique_ptr<Tracker> tracker;
  auto tracker_for = [&](size_t i) -> Tracker& {
    std::optional<Eigen::Vector2d> near = priors[i];
    if (tracker && tracker->LastPose()) near = *tracker->LastPose() * centre;
    std::vector<int> tiles = near ? map->manifest().TilesNear(*near, radius_px) : all;
    if (tiles.empty()) tiles = all;  // the track left the tiles: search them all
    std::shared_ptr<const ShardSearch> s = map->Search(tiles);
    if (s != search) {
      auto next = std::make_unique<Tracker>(*s->localizer, o.tracking);
      if (tracker) next->TakeStateFrom(*tracker);
      tracker = std::move(next);
      search = s;
    }
    summary->shards.Add(near.has_value(), tiles.size(), s->area_m2);
    return *tracker;
  };
  TrackSequence(o, tracker_for, map->header(), set, rows, failure, summary, progress);
  summary->shards.Finish(set.queries.size());
}

}  // namespace

void ShardSearchSummary::Add(bool with_prior, size_t tiles_searched, double area_m2) {
  queries_with_prior += with_prior;
  mean_tiles_searched += static_cast<double>(tiles_searched);
  mean_area_searched_m2 += area_m2;
}

void ShardSearchSummary::Finish(size_t queries) {
  queries_all_tiles = queries - queries_with_prior;
  if (queries == 0) return;
  mean_tiles_searched /= static_cast<double>(queries);
  mean_area_searched_m2 /= static_cast<double>(queries);
}

namespace {

double PeakRssBytes() {
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss * 1024.0;  // kilobytes on Linux
}

// results.csv (or the TUM trajectory) to --out or stdout.
void WriteLocateResults(const LocateStageOptions& o, const MapDatabase& db, const QuerySet& set,
                        const std::vector<ResultRow>& rows, const LocateStageSummary& summary) {
  ResultsLayout layout;
  layout.mm_per_px = db.mm_per_px;
  layout.geo_anchor = db.geo_anchor;
  layout.truth = summary.has_truth;
  layout.mode = o.track;
  const std::string text = o.format == "tum" ? TumResults(o, db, set, rows) : ResultsCsvText(rows, layout);
  if (o.out.empty()) {
    std::fputs(text.c_str(), stdout);
  } else {
    WriteFileAtomic(o.out, text);
  }
}

}  // namespace

LocateStageSummary RunShardedLocateStage(const LocateStageOptions& o, const ProgressCallback& progress);

LocateStageSummary RunLocateStage(const LocateStageOptions& o, const StageProgress& stage_progress) {
  if (!o.Check()) throw UsageError("locate: invalid options (see message above)");
  const ProgressCallback progress = stage_progress.Loop("queries");
  {
    std::vector<std::string> inputs = CaptureIndexFiles(o.capture);
    for (const std::string& f : CaptureIndexFiles(o.camera_from)) inputs.push_back(f);
    for (const std::string& f : {o.db, o.image, o.list, o.priors}) inputs.push_back(f);
    RefuseOutputIsInput(o.out, inputs, "locate");
  }
  LocateStageSummary summary;
  if (IsShardManifest(o.db)) return RunShardedLocateStage(o, progress);
  if (!o.prior.empty() || !o.prior_map.empty() || !o.priors.empty())
    throw UsageError("locate: a prior (--prior, --prior-map, --priors) needs a sharded map: --db MANIFEST of build-db --shard-m; " +
                     o.db + " is one database");
  auto t0 = Clock::now();
  const MapDatabase db = ReadMapDatabase(o.db);
  summary.load_seconds = Since(t0);
  summary.db_bytes_per_image = static_cast<double>(fs::file_size(o.db)) / std::max<size_t>(db.images.size(), 1);
  const LocateOptions locate = SettingsFromDatabase(o, db);
  const Localizer localizer(db, locate);
  summary.index_seconds = localizer.index_seconds();
  const QuerySet set = ReadQueries(o, db, &summary);
  summary.queries = set.queries.size();

  std::vector<ResultRow> rows(set.queries.size());
  for (size_t i = 0; i < rows.size(); ++i) rows[i].image = set.queries[i].shown;
  std::vector<std::string> failure(rows.size());  // "FILE: problem" of a frame that failed
  std::vector<VoteMap> votes(std::min<size_t>(rows.size(), o.debug_dir.empty() ? 0 : o.debug_max));
  t0 = Clock::now();
  if (o.track) {
    Tracker tracker(localizer, o.tracking);
    TrackSequence(o, [&](size_t) -> Tracker& { return tracker; }, db, set, &rows, &failure, &summary, progress);
  } else {
    LocateEach(o, localizer, set, &rows, &failure, &votes, progress);
  }
  summary.wall_seconds = Since(t0);
  ReportFailures(failure, &summary);
  summary.peak_rss_bytes = PeakRssBytes();
  for (size_t i = 0; i < votes.size(); ++i) {
    const std::string stem = fs::path(set.queries[i].shown).stem().string();
    WriteImage((fs::path(o.debug_dir) / (stem + "_votes.png")).string(),
               RenderVoteHeatMap(db, votes[i], o.locate.vote.cell_px));
  }
  Tally(set, &rows, &summary);
  WriteLocateResults(o, db, set, rows, summary);
  return summary;
}

LocateStageSummary RunShardedLocateStage(const LocateStageOptions& o, const ProgressCallback& progress) {
  if (!o.debug_dir.empty()) throw UsageError("locate: --debug-dir heat maps need one database (.mgpsdb), not the manifest " + o.db);
  LocateStageSummary summary;
  summary.sharded = true;
  auto t0 = Clock::now();
  // The first tile's header stands for the map (frame size, SIFT settings, source).
  ShardedMap map(o.db, o.locate, o.shard_cache);
  map.SetLocateOptions(SettingsFromDatabase(o, map.header()));
  summary.shards.tiles = map.manifest().tiles.size();
  const QuerySet set = ReadQueries(o, map.header(), &summary);
  summary.queries = set.queries.size();
  const std::vector<std::optional<Eigen::Vector2d>> priors = QueryPriors(o, map.manifest(), set);
  const double header_seconds = Since(t0);
  std::vector<ResultRow> rows(set.queries.size());
  for (size_t i = 0; i < rows.size(); ++i) rows[i].image = set.queries[i].shown;
  std::vector<std::string> failure(rows.size());
  t0 = Clock::now();
  if (o.track) {
    TrackInShards(o, &map, set, priors, &rows, &failure, &summary, progress);
  } else {
    LocateInShards(o, &map, set, priors, &rows, &failure, &summary, progress);
  }
  summary.wall_seconds = Since(t0);
  summary.load_seconds = header_seconds + map.load_seconds();
  summary.index_seconds = map.index_seconds();
  summary.shards.tile_loads = map.tile_loads();
  summary.shards.searches_built = map.searches_built();
  uint64_t bytes = 0, images = 0;
  for (const ShardTile& t : map.manifest().tiles) {
    std::error_code ec;
    bytes += fs::file_size(fs::path(o.db).parent_path() / t.file, ec);
    images += t.images;
  }
  summary.db_bytes_per_image = static_cast<double>(bytes) / std::max<uint64_t>(images, 1);
  ReportFailures(failure, &summary);
  summary.peak_rss_bytes = PeakRssBytes();
  Tally(set, &rows, &summary);
  WriteLocateResults(o, map.header(), set, rows, summary);
  return summary;
}

}  // namespace mgps
