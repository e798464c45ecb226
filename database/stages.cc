#include "database/stages.h"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <limits>
#include <map>
#include <sstream>

#include <GeographicLib/LocalCartesian.hpp>
#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/parallel.h"
#include "datasets/capture.h"
#include "datasets/feature_stage.h"
#include "datasets/geo_anchor.h"
#include "datasets/trajectory.h"
#include "datasets/microgps.h"
#include "datasets/pose_table.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;
// Failed frames named one by one on stderr, the rest counted.
constexpr size_t kMaxFailureWarnings = 20;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string CsvField(const std::string& s) { return CsvQuote(s); }

// RAII: OpenCV's own threads off while we parallelize over frames.
struct SingleThreadedOpenCv {
  int saved = cv::getNumThreads();
  SingleThreadedOpenCv() { cv::setNumThreads(1); }
  ~SingleThreadedOpenCv() { cv::setNumThreads(saved); }
};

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
  return db.Check();
}

BuildDbStageSummary RunBuildDbStage(const BuildDbStageOptions& o, const ProgressCallback& progress,
                                    const ProgressCallback& repeat_progress) {
  if (!o.Check()) throw UsageError("build-db: invalid options (see message above)");
  const auto t0 = Clock::now();
  const std::string basis_path = o.basis.empty() ? UniversalBasisPath() : o.basis;
  const std::string out = !o.out.empty() ? o.out : (fs::path(o.work) / "map.mgpsdb").string();
  {
    // Refused before any work: the output must not be one of the files this stage reads.
    std::vector<std::string> inputs = CaptureIndexFiles(o.capture);
    inputs.push_back(basis_path);
    if (o.poses != "truth")
      inputs.push_back(!o.poses.empty() ? o.poses : o.work.empty() ? "" : (fs::path(o.work) / "poses.csv").string());
    if (!o.work.empty()) inputs.push_back(FeatureSettingsPath(o.work));
    if (!o.microgps.empty()) {
      inputs.push_back(o.microgps);
      inputs.push_back((fs::path(o.microgps) / "database.txt").string());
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
    std::string poses = o.poses;
    if (poses.empty()) {
      poses = (fs::path(o.work) / "poses.csv").string();
      if (o.work.empty() || !fs::exists(poses))
        throw FileError(poses, "no map poses yet (run mapping first, or build from the capture's "
                               "ground truth with --poses truth)");
    }
    std::map<FrameId, Sim2> pose_of;
    if (poses == "truth") {
      if (!capture.HasTruth())
        throw FileError(o.capture + "/frames.csv", "--poses truth: the capture has no ground-truth poses");
      for (const FrameRecord& f : capture.frames)
        if (f.has_truth)
          pose_of[f.index] = Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t);
      source = "truth (" + (capture.info.truth_source.empty() ? std::string("capture") : capture.info.truth_source) + ")";
    } else {
      // One map: the largest component (0); the others have unrelated coordinates.
      size_t other_maps = 0;
      for (const FramePose& p : ReadPoseTable(poses)) {
        if (p.component != 0) {
          ++other_maps;
          continue;
        }
        pose_of[p.index] = Sim2(p.scale, p.map_from_frame.theta, p.map_from_frame.t);
      }
      if (other_maps)
        LogWarning("build-db: " + std::to_string(other_maps) + " frames of " + poses +
                   " belong to smaller maps (components > 0) and are left out");
      // The file's name only: the same map built in another folder gives the same bytes.
      source = "poses " + fs::path(poses).filename().string();
      // A map from the mapping stages sits on the globe by `mgps georef` (its pixel frame is
      // not the capture's truth frame, so the capture's anchor does not apply).
      std::error_code ec;
      if (!o.work.empty() && fs::weakly_canonical(fs::path(poses).parent_path(), ec) == fs::weakly_canonical(o.work, ec)) {
        const bool capture_anchor = geo.has_value();
        geo = ReadGeoAnchor(GeoAnchorPath(o.work));
        if (geo)
          LogInfo("build-db: geo anchor from " + GeoAnchorPath(o.work));
        else if (capture_anchor)
          LogWarning("build-db: the capture's geo anchor is for its truth poses, not for the mapped " + poses +
                     "; the map has none (run mgps georef)");
      }
    }
    std::vector<const FrameRecord*> frames;
    for (const FrameRecord& f : capture.frames) {
      auto it = pose_of.find(f.index);
      if (it == pose_of.end()) continue;
      sources.push_back({f.file, it->second});
      frames.push_back(&f);
    }
    if (sources.size() < capture.frames.size())
      LogWarning("build-db: " + std::to_string(capture.frames.size() - sources.size()) +
                 " frames have no pose and are left out");
    const std::string settings_text = FeatureSettingsText(o.db.sift, capture.info.camera);
    if (!o.work.empty() && o.reuse_features) {
      // Reused .feat files must have been made with this stage's SIFT settings, and no features
      // stage may be writing them meanwhile.
      features_lock = std::make_unique<FolderLock>((fs::path(o.work) / "features").string(),
                                                   FolderLock::Mode::kShared, "build-db");
      const std::string settings = FeatureSettingsPath(o.work);
      if (fs::exists(settings) && ReadFileBytes(settings) != settings_text)
        throw UsageError("build-db: " + settings + " records other SIFT settings or another camera than this build-db's (" +
                         DescribeSift(o.db.sift) + "); run `mgps features` again with these settings, or give build-db "
                         "the ones the features were made with");
    }
    const uint32_t tag = FeatureSettingsTag(settings_text);
    loader = [&, frames, tag](size_t i) {
      const FrameRecord& f = *frames[i];
      if (!o.work.empty() && o.reuse_features) {
        const std::string feat = FeaturePath(o.work, f);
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
    const std::string list = (fs::path(root) / "database.txt").string();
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
  WriteMapDatabase(summary.out, db);
  summary.images = db.images.size();
  summary.features = db.features.size();
  summary.file_bytes = static_cast<size_t>(fs::file_size(summary.out));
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
  return locate.Check() && tracking.Check();
}

void PoseError(const Rigid2& estimate, const Sim2& truth, int width, int height, double* error_px,
               double* error_rad) {
  const Eigen::Vector2d c(0.5 * (width - 1), 0.5 * (height - 1));
  *error_px = (estimate * c - truth * c).norm();
  *error_rad = AngleDistance(estimate.theta, truth.theta);
}

std::map<int64_t, Rigid2> ReadOdometry(const std::string& path, double mm_per_px, int width, int height) {
  const CsvTable table = CsvTable::Read(path, "timestamp_us");
  table.Require({"timestamp_us", "dx_mm", "dy_mm", "dtheta_rad"}, "odometry");
  const Eigen::Vector2d c(0.5 * (width - 1), 0.5 * (height - 1));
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

LocateStageSummary RunLocateStage(const LocateStageOptions& o, const ProgressCallback& progress) {
  if (!o.Check()) throw UsageError("locate: invalid options (see message above)");
  {
    std::vector<std::string> inputs = CaptureIndexFiles(o.capture);
    for (const std::string& f : CaptureIndexFiles(o.camera_from)) inputs.push_back(f);
    for (const std::string& f : {o.db, o.image, o.list}) inputs.push_back(f);
    RefuseOutputIsInput(o.out, inputs, "locate");
  }
  LocateStageSummary summary;
  auto t0 = Clock::now();
  const MapDatabase db = ReadMapDatabase(o.db);
  summary.load_seconds = Since(t0);
  summary.db_bytes_per_image = static_cast<double>(fs::file_size(o.db)) / std::max<size_t>(db.images.size(), 1);
  LocateOptions locate = o.locate;
  if (db.sift) {
    // Queries are extracted as the map's features were.
    if (o.sift_given && !SameSiftSettings(o.locate.sift, *db.sift))
      throw UsageError("locate: the SIFT flags (" + DescribeSift(o.locate.sift) + ") differ from those " + o.db +
                       " was built with (" + DescribeSift(*db.sift) + "); leave them out, locate uses the database's");
    locate.sift = *db.sift;
  }
  const Localizer localizer(db, locate);
  summary.index_seconds = localizer.index_seconds();

  struct Query {
    std::string shown;  // as given in the list / capture
    std::string path;   // to read
    const FrameRecord* frame = nullptr;
  };
  std::vector<Query> queries;
  Capture capture;
  const CameraModel* camera = nullptr;
  int width = db.frame_width, height = db.frame_height;
  Capture camera_capture;
  if (!o.camera_from.empty() && o.capture.empty()) {
    camera_capture = ReadCapture(o.camera_from);
    camera = &camera_capture.info.camera;
  }
  if (!o.image.empty()) {
    queries.push_back({o.image, o.image, nullptr});
  } else if (!o.list.empty()) {
    const fs::path dir = fs::path(o.list).parent_path();
    for (const std::string& p : ReadTestList(o.list)) queries.push_back({p, (dir / p).string(), nullptr});
  } else {
    // A missing frame is one bad frame (its row says so), not a bad capture.
    capture = ReadCapture(o.capture, /*require_images=*/false);
    camera = &capture.info.camera;
    width = camera->width;
    height = camera->height;
    if (std::abs(camera->mm_per_px - db.mm_per_px) > 1e-3 * db.mm_per_px)
      LogWarning("locate: the capture has " + FormatFixed(camera->mm_per_px, 4) + " mm/px, the map " +
                 FormatFixed(db.mm_per_px, 4) + ": feature scales will not match");
    for (const FrameRecord& f : capture.frames) queries.push_back({f.file, capture.ImagePath(f), &f});
    // The truth is comparable only with a map built in the truth's frame; a mapped map has its
    // own origin (mgps eval aligns the two).
    summary.has_truth = capture.HasTruth() && db.source.rfind("truth", 0) == 0;
    if (capture.HasTruth() && !summary.has_truth)
      LogInfo("locate: the map's poses are not the truth's frame; compare with the truth through mgps eval");
  }
  summary.queries = queries.size();

  std::vector<LocateResult> results(queries.size());
  std::vector<std::string> failure(queries.size());  // "FILE: problem" of a frame that failed
  std::vector<VoteMap> votes(std::min<size_t>(queries.size(), o.debug_dir.empty() ? 0 : o.debug_max));
  std::atomic<size_t> done{0};
  t0 = Clock::now();
  // One bad frame does not stop the batch: its row says why, the summary counts it.
  auto attempt = [&](size_t i, const auto& localize) {
    try {
      localize();
    } catch (const QueryImageError& e) {
      results[i] = LocateResult();
      results[i].reason = "refused image: " + e.problem();
      failure[i] = e.what();
    } catch (const FileError& e) {
      results[i] = LocateResult();
      results[i].reason = "unreadable image: " + e.problem();
      failure[i] = e.what();
    } catch (const cv::Exception& e) {
      results[i] = LocateResult();
      results[i].reason = std::string("unreadable image: OpenCV: ") + e.what();
      failure[i] = queries[i].path + ": " + results[i].reason;
    }
  };
  std::vector<TrackMode> modes(queries.size(), TrackMode::kLost);
  if (o.track) {
    // One sequence, in order: each frame predicted from the ones before.
    Tracker tracker(localizer, o.tracking);
    const std::map<int64_t, Rigid2> odometry =
        o.odometry.empty() ? std::map<int64_t, Rigid2>() : ReadOdometry(o.odometry, db.mm_per_px, width, height);
    for (size_t i = 0; i < queries.size(); ++i) {
      attempt(i, [&]() {
        const auto t_read = Clock::now();
        const cv::Mat image = localizer.ReadQueryImage(queries[i].path, camera);
        const FeatureSet features = QueryFeatures(image, locate.sift, camera);
        const double t_features = Since(t_read);
        const Rigid2* motion = nullptr;
        if (queries[i].frame) {
          auto it = odometry.find(queries[i].frame->timestamp_us);
          if (it != odometry.end()) motion = &it->second;
        }
        TrackResult r = tracker.Track(features, image.size(), motion);
        r.locate.timings.features = t_features;
        r.locate.timings.total += t_features;
        summary.tracked += r.mode == TrackMode::kTracked;
        modes[i] = r.mode;
        results[i] = std::move(r.locate);
      });
      if (progress) progress(i + 1, queries.size());
    }
  } else {
    SingleThreadedOpenCv cv_threads;
    ParallelFor(queries.size(), o.threads, [&](size_t i) {
      attempt(i, [&]() {
        results[i] = localizer.LocateImage(queries[i].path, camera, i < votes.size() ? &votes[i] : nullptr);
      });
      const size_t d = ++done;
      if (progress) progress(d, queries.size());
    });
  }
  summary.wall_seconds = Since(t0);
  for (size_t i = 0; i < queries.size(); ++i) {
    if (failure[i].empty()) continue;
    if (++summary.failed <= kMaxFailureWarnings) LogWarning("locate: " + failure[i]);
  }
  if (summary.failed > kMaxFailureWarnings)
    LogWarning("locate: " + std::to_string(summary.failed - kMaxFailureWarnings) +
               " more frames failed (the reason column of the results says why)");
  {
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    summary.peak_rss_bytes = ru.ru_maxrss * 1024.0;  // kilobytes on Linux
  }
  for (size_t i = 0; i < votes.size(); ++i) {
    const std::string stem = fs::path(queries[i].shown).stem().string();
    WriteImage((fs::path(o.debug_dir) / (stem + "_votes.png")).string(),
               RenderVoteHeatMap(db, votes[i], o.locate.cell_px));
  }

  std::unique_ptr<GeographicLib::LocalCartesian> geo;
  if (db.geo_anchor)
    geo = std::make_unique<GeographicLib::LocalCartesian>(db.geo_anchor->latitude_deg, db.geo_anchor->longitude_deg,
                                                          db.geo_anchor->height_m);
  std::ostringstream csv;
  csv << "image,localized,x_px,y_px,theta,scale,x_mm,y_mm,lat,lon,heading_deg,features,matches,peak_votes,"
         "second_peak_votes,inliers,second_inliers,rms_px,confidence,log10_nfa,reason,deblur_deg,t_features_ms,"
         "t_projection_ms,t_search_ms,t_voting_ms,t_ransac_ms,t_total_ms";
  if (summary.has_truth) csv << ",err_px,err_deg,correct";
  if (o.track) csv << ",mode";
  csv << "\n";
  std::vector<double> errors;
  for (size_t i = 0; i < queries.size(); ++i) {
    const LocateResult& r = results[i];
    csv << CsvField(queries[i].shown) << "," << (r.localized ? 1 : 0);
    if (r.localized) {
      const Rigid2& m = r.map_from_frame;
      csv << "," << FormatFixed(m.t.x(), 3) << "," << FormatFixed(m.t.y(), 3) << "," << FormatFixed(m.theta, 6) << ","
          << FormatFixed(r.scale, 5) << ","
          << FormatFixed(m.t.x() * db.mm_per_px, 3) << "," << FormatFixed(m.t.y() * db.mm_per_px, 3);
      if (geo) {
        // Map x axis at azimuth az (clockwise from north), map y 90 degrees clockwise from it.
        const double az = db.geo_anchor->azimuth_deg * M_PI / 180.0;
        const double x = m.t.x() * db.mm_per_px * 1e-3, y = m.t.y() * db.mm_per_px * 1e-3;
        const double east = x * std::sin(az) + y * std::cos(az);
        const double north = x * std::cos(az) - y * std::sin(az);
        double lat, lon, h;
        geo->Reverse(east, north, 0.0, lat, lon, h);
        double heading = std::fmod(db.geo_anchor->azimuth_deg + m.theta * 180.0 / M_PI, 360.0);
        if (heading < 0) heading += 360.0;
        csv << "," << FormatFixed(lat, 9) << "," << FormatFixed(lon, 9) << "," << FormatFixed(heading, 4);
      } else {
        csv << ",,,";
      }
    } else {
      csv << ",,,,,,,,,";
    }
    csv << "," << r.features << "," << r.matches << "," << r.peak_votes << "," << r.second_peak_votes << ","
        << r.inliers << "," << r.second_inliers << "," << FormatFixed(r.rms_px, 3) << "," << FormatFixed(r.confidence, 4) << ","
        << FormatFixed(r.log10_nfa, 1) << "," << CsvField(r.reason) << ","
        << (r.localized && r.deblur_deg >= 0 ? FormatFixed(r.deblur_deg, 1) : "");
    const LocateTimings& t = r.timings;
    for (double s : {t.features, t.projection, t.search, t.voting, t.ransac, t.total}) csv << "," << FormatFixed(s * 1e3, 2);
    summary.mean.features += t.features;
    summary.mean.projection += t.projection;
    summary.mean.search += t.search;
    summary.mean.voting += t.voting;
    summary.mean.ransac += t.ransac;
    summary.mean.total += t.total;
    if (r.localized) ++summary.localized;
    if (summary.has_truth) {
      const FrameRecord& f = *queries[i].frame;
      if (f.has_truth && r.localized) {
        double e_px, e_rad;
        PoseError(r.map_from_frame, Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t),
                  width, height, &e_px, &e_rad);
        const bool ok = e_px <= 30.0 && e_rad <= 1.5 * M_PI / 180.0;
        csv << "," << FormatFixed(e_px, 3) << "," << FormatFixed(e_rad * 180.0 / M_PI, 4) << "," << (ok ? 1 : 0);
        if (ok) {
          ++summary.correct;
          errors.push_back(e_px);
        } else {
          ++summary.wrong_localized;
        }
      } else {
        csv << ",,,0";
      }
    }
    if (o.track) csv << "," << TrackModeName(modes[i]);
    csv << "\n";
  }
  if (!queries.empty()) {
    const double n = static_cast<double>(queries.size());
    LocateTimings& m = summary.mean;
    m.features /= n, m.projection /= n, m.search /= n, m.voting /= n, m.ransac /= n, m.total /= n;
  }
  if (!errors.empty()) {
    std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
    summary.median_error_px = errors[errors.size() / 2];
  }
  std::string text = csv.str();
  if (o.format == "tum") {
    std::vector<TrajectoryPose> trajectory;
    for (size_t i = 0; i < queries.size(); ++i) {
      if (!results[i].localized) continue;
      const double t = queries[i].frame ? queries[i].frame->timestamp_us * 1e-6 : static_cast<double>(i);
      trajectory.push_back(CameraPose(t, results[i].map_from_frame, width, height));
    }
    text = TumText(trajectory, db.mm_per_px, (o.track ? "mgps track in " : "mgps locate in ") + o.db);
  }
  if (o.out.empty()) {
    std::fputs(text.c_str(), stdout);
  } else {
    WriteFileAtomic(o.out, text);
  }
  return summary;
}

}  // namespace mgps
