#include "simulation/path_sim.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/log.h"
#include "database/map_database.h"
#include "database/stages.h"
#include "mapping/feature_stage.h"
#include "simulation/noise.h"
#include "stitching/mosaic.h"
#include "stitching/photometry.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

// Seeds of the simulation's random streams (SubSeed layers of PathSimOptions::seed).
constexpr uint64_t kSlipLayer = 201;
constexpr uint64_t kEncoderLayer = 202;
constexpr uint64_t kCameraNoiseLayer = 203;
constexpr uint64_t kExposureLayer = 204;

bool Fail(const char* what) {
  std::cerr << "PathSimOptions: " << what << "\n";
  return false;
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Ground px of a frame pixel from ground mm of the robot (the camera at the robot's origin, its
// frame's x axis forward): map_from_frame = ground_px_from_robot * robot_from_frame_px.
Rigid2 RobotToPx(const Rigid2& ground_from_robot_mm, double mm_per_px) {
  return Rigid2(ground_from_robot_mm.theta, ground_from_robot_mm.t / mm_per_px);
}

// Everything that decides the map's images and database, one "name = value" a line.
std::string MapKey(const SynthOptions& g) {
  std::ostringstream o;
  o.precision(17);
  const CameraEffectsOptions& e = g.effects;
  o << "# simulate-path map, version 1\n"
    << "texture = " << g.texture << "\nphoto = " << g.photo << "\nphoto_mm_per_px = " << g.photo_mm_per_px
    << "\narea_m = " << g.area_width_m << " x " << g.area_height_m << "\nseed = " << g.seed << "\nframe = " << g.width
    << " x " << g.height << "\nmm_per_px = " << g.mm_per_px << "\ncamera_height_mm = " << g.camera_height_mm
    << "\noverlap = " << g.overlap_along << " " << g.overlap_across << "\njitter = " << g.heading_jitter_deg << " "
    << g.position_jitter_mm << " " << g.height_jitter << "\nspeed_mm_s = " << g.speed_mm_s
    << "\nsupersample = " << g.supersample << "\nimage_format = " << g.image_format << "\neffects = " << e.distortion
    << " " << e.k1 << " " << e.k2 << " " << e.vignetting << " " << e.vignetting_strength << " " << e.exposure << " "
    << e.exposure_jitter << " " << e.noise << " " << e.read_noise << " " << e.shot_noise << " " << e.motion_blur
    << " " << e.motion_blur_px << " " << e.defocus << " " << e.defocus_sigma_px << "\ndatabase = defaults, truth poses\n";
  return o.str();
}

}  // namespace

SynthOptions PathSimGround() {
  SynthOptions g;
  g.width = 640;
  g.height = 480;
  g.mm_per_px = 0.16;
  g.texture = "asphalt";
  g.session = "test";
  return g;
}

bool PathSimOptions::Check() const {
  if (out.empty()) return Fail("out (the output folder) must be given");
  if (path.empty()) return Fail("path must be figure-eight, lawn-mower or a waypoint CSV file");
  const bool generated = path == "figure-eight" || path == "lawn-mower";
  if (generated && !(length_m > 0 && length_m <= 1000)) return Fail("length_m must be in (0, 1000]");
  if (!(figure_eight_radius_mm > 0)) return Fail("figure_eight_radius_mm must be > 0");
  if (!(row_length_mm > 0) || !(row_spacing_mm > 0)) return Fail("row_length_mm and row_spacing_mm must be > 0");
  if (!(margin_mm >= 0)) return Fail("margin_mm must be >= 0");
  if (!(camera_rate_hz > 0 && camera_rate_hz <= 1000)) return Fail("camera_rate_hz must be in (0, 1000]");
  if (control_steps_per_frame < 1 || control_steps_per_frame > 1000) {
    return Fail("control_steps_per_frame must be in [1, 1000]");
  }
  if (hard_day_run_frames < 1) return Fail("hard_day_run_frames must be >= 1");
  if (!(plot_mm_per_px > 0)) return Fail("plot_mm_per_px must be > 0");
  if (threads < 0) return Fail("threads must be >= 0");
  return ground.Check() && drive.Check() && odometry.Check() && pursuit.Check() && tracking.Check();
}

void PlacePath(const PathSimOptions& options, RobotPath* path, SynthOptions* ground) {
  *ground = options.ground;
  const double keep = 0.5 * std::hypot(ground->width, ground->height) * ground->mm_per_px + options.margin_mm;
  RobotPath p;
  if (options.path == "figure-eight") {
    p = RobotPath::FigureEight(options.figure_eight_radius_mm, options.length_m * 1000.0);
  } else if (options.path == "lawn-mower") {
    p = RobotPath::LawnMower(options.row_length_mm, options.row_spacing_mm, options.length_m * 1000.0);
  } else {
    p = RobotPath::ReadCsv(options.path);
  }
  Eigen::Vector2d lo, hi;
  p.Bounds(&lo, &hi);
  const bool generated = options.path == "figure-eight" || options.path == "lawn-mower";
  if (generated) {
    p = p.Shifted(Eigen::Vector2d(keep, keep) - lo);
    p.Bounds(&lo, &hi);
  } else if (lo.x() < keep || lo.y() < keep) {
    throw UsageError("--path " + options.path + ": waypoints must be at least " + FormatFixed(keep, 1) +
                     " mm from the ground's origin (half a frame diagonal plus --margin-mm); the lowest are x " +
                     FormatFixed(lo.x(), 1) + ", y " + FormatFixed(lo.y(), 1));
  }
  ground->area_width_m = (hi.x() + keep) / 1000.0;
  ground->area_height_m = (hi.y() + keep) / 1000.0;
  if (ground->area_width_m * ground->area_height_m > 25.0) {
    throw UsageError("--path " + options.path + ": the ground would be " + FormatFixed(ground->area_width_m, 2) +
                     " x " + FormatFixed(ground->area_height_m, 2) + " m, over the 25 m^2 simulate-path maps");
  }
  *path = p;
}

std::vector<PathSample> DrivePath(const PathSimOptions& options, const RobotPath& path, const SynthOptions& ground,
                                  const Localizer* localizer, const ProgressCallback& progress) {
  const double dt = 1.0 / (options.camera_rate_hz * options.control_steps_per_frame);
  const Eigen::Vector2d start_dir = path.DirectionAt(0);
  const Rigid2 start(std::atan2(start_dir.y(), start_dir.x()), path.PointAt(0));
  DifferentialDrive robot(options.drive, start, SubSeed(options.seed, kSlipLayer));
  WheelOdometry odometry(options.odometry, options.drive.wheel_base_mm, start, SubSeed(options.seed, kEncoderLayer));
  PurePursuit pursuit(path, options.pursuit);
  const double expected_s = path.length_mm() / options.pursuit.speed_mm_s;
  const size_t max_steps = static_cast<size_t>(std::ceil(3 * expected_s / dt)) + 1;
  const size_t expected_steps = static_cast<size_t>(std::ceil(expected_s / dt)) + 1;

  // The camera and the frames' renderer (the test day of the ground).
  SynthOptions day = ground;
  day.session = "test";
  std::unique_ptr<SynthGround> ground_day;
  std::unique_ptr<Tracker> tracker;
  CameraModel camera;
  if (localizer) {
    ground_day = std::make_unique<SynthGround>(day, true);
    tracker = std::make_unique<Tracker>(*localizer, options.tracking);
    camera = SynthCamera(day);
  }
  const double mm_per_px = day.mm_per_px;
  const Eigen::Vector2d centre_px(0.5 * (day.width - 1), 0.5 * (day.height - 1));
  const Rigid2 frame_from_robot_px(0.0, centre_px), robot_px_from_frame(0.0, -centre_px);
  std::mt19937_64 exposure_rng(SubSeed(options.seed, kExposureLayer));
  std::normal_distribution<double> normal(0.0, 1.0);
  double exposure_state = 0;
  const uint64_t noise_seed = SubSeed(options.seed, kCameraNoiseLayer);

  std::vector<PathSample> run;
  Rigid2 estimate = start, odometry_at_last_frame = start;
  double truth_s = 0;
  double v = 0;
  for (size_t k = 0; k < max_steps; ++k) {
    PathSample sample;
    sample.time_s = k * dt;
    const Rigid2 truth = robot.ground_from_robot();
    if (localizer && k % options.control_steps_per_frame == 0) {
      const int f = static_cast<int>(k / options.control_steps_per_frame);
      PlannedFrame frame;
      frame.map_from_frame = Sim2(RobotToPx(truth, mm_per_px) * robot_px_from_frame);
      frame.motion_in_map = Eigen::Vector2d(std::cos(truth.theta), std::sin(truth.theta)) * (v < 0 ? -1.0 : 1.0);
      frame.timestamp_us = static_cast<int64_t>(std::llround(sample.time_s * 1e6));
      if (day.effects.exposure) {
        exposure_state = 0.9 * exposure_state + std::sqrt(1 - 0.81) * day.effects.exposure_jitter * normal(exposure_rng);
      }
      frame.exposure = 1.0 + exposure_state;
      if (day.test.hard.Any()) DrawHardDay(day, f, f / options.hard_day_run_frames, &frame);
      const cv::Mat image = RenderFrame(*ground_day, camera, day, true, frame, HashCell(f, noise_seed));
      // The odometry's motion since the last frame, in frame px (frame_from_robot_px conjugates).
      const Rigid2 moved = odometry_at_last_frame.Inverse() * odometry.ground_from_robot();
      const Rigid2 last_from_this = frame_from_robot_px * RobotToPx(moved, mm_per_px) * robot_px_from_frame;
      const TrackResult r = tracker->TrackFrame(image, &camera, f > 0 ? &last_from_this : nullptr);
      odometry_at_last_frame = odometry.ground_from_robot();
      sample.frame = f;
      sample.mode = r.mode;
      if (r.mode != TrackMode::kLost) {
        const Rigid2 fix = r.locate.map_from_frame * frame_from_robot_px;
        estimate = Rigid2(fix.theta, fix.t * mm_per_px);
      }
    }
    const RobotPath::Projection p = path.Project(truth.t, truth_s - 100.0, truth_s + 300.0);
    truth_s = p.s_mm;
    sample.truth = truth;
    sample.estimate = localizer ? estimate : odometry.ground_from_robot();
    sample.s_mm = p.s_mm;
    sample.cross_track_mm = p.offset_mm;
    run.push_back(sample);
    if (progress) progress(std::min(k + 1, expected_steps), expected_steps);
    const DriveCommand c = pursuit.Steer(sample.estimate);
    if (pursuit.finished()) break;
    v = c.v_mm_s;
    const WheelTravel wheels = robot.Step(c.v_mm_s, c.omega, dt);
    const Rigid2 step = odometry.Integrate(wheels);
    estimate = estimate * step;
    estimate.theta = WrapAngle(estimate.theta);
  }
  if (progress) progress(expected_steps, expected_steps);
  return run;
}

CrossTrackStats SummarizeCrossTrack(const std::vector<PathSample>& run) {
  CrossTrackStats s;
  if (run.empty()) return s;
  double sum2 = 0;
  for (const PathSample& p : run) {
    sum2 += p.cross_track_mm * p.cross_track_mm;
    s.max_mm = std::max(s.max_mm, std::abs(p.cross_track_mm));
  }
  s.steps = run.size();
  s.rms_mm = std::sqrt(sum2 / run.size());
  s.final_mm = run.back().cross_track_mm;
  s.duration_s = run.back().time_s;
  return s;
}

namespace {

std::string F(double v, int digits = 3) { return FormatFixed(v, digits); }

std::string PoseColumns(const Rigid2& pose) { return F(pose.t.x()) + "," + F(pose.t.y()) + "," + F(pose.theta, 6); }

// Draws the map's mosaic (of the capture map_capture), the path and both true trajectories;
// below them the cross-track error over time on a log scale.
cv::Mat PlotPaths(const PathSimOptions& options, const SynthOptions& ground_options, const std::string& map_capture,
                  const RobotPath& path, const std::vector<PathSample>& fused,
                  const std::vector<PathSample>& odometry_only) {
  const double area_w = ground_options.area_width_m * 1000.0, area_h = ground_options.area_height_m * 1000.0;
  Eigen::Vector2d lo(0, 0), hi(area_w, area_h);
  for (const auto* run : {&fused, &odometry_only})
    for (const PathSample& p : *run) {
      lo = lo.cwiseMin(p.truth.t);
      hi = hi.cwiseMax(p.truth.t);
    }
  lo -= Eigen::Vector2d(20, 20);
  hi += Eigen::Vector2d(20, 20);
  // The longer side between 600 and 1600 px.
  const double extent = std::max(hi.x() - lo.x(), hi.y() - lo.y());
  const double mm_px = std::clamp(options.plot_mm_per_px, extent / 1600.0, extent / 600.0);
  const int w = static_cast<int>(std::ceil((hi.x() - lo.x()) / mm_px));
  const int h = static_cast<int>(std::ceil((hi.y() - lo.y()) / mm_px));
  const int legend_h = 28, chart_h = 240;
  cv::Mat canvas(h + legend_h + chart_h, std::max(w, 600), CV_8UC3, cv::Scalar(40, 40, 40));
  // The map's mosaic under the lines, dimmed so that they stand out: the renderer of `mgps
  // mosaic` over the map's frames at their truth poses, with its flat field and gains. Output
  // pixel (u, v) of Render shows map point (x0 + (u + 0.5) / scale - 0.5, ...); canvas pixel
  // (x, y) shows ground point lo + (x + 0.5) * mm_px, map point that over mm_per_px.
  const Capture map = ReadCapture(map_capture);
  std::vector<MosaicFrame> frames;
  for (const FrameRecord& f : map.frames) frames.push_back({f.index, map.ImagePath(f), f.TruthSimilarity()});
  MosaicOptions mo;
  mo.threads = options.threads;
  mo.photometry.threads = options.threads;
  MosaicRenderer renderer(map.info.camera, frames, mo);
  renderer.SetPhotometry(EstimatePhotometry(map.info.camera, frames, mo.photometry));
  const double map_mm_per_px = ground_options.mm_per_px, scale = map_mm_per_px / mm_px;
  const cv::Rect rect(static_cast<int>(std::lround((lo.x() / map_mm_per_px + 0.5 - renderer.x0()) * scale)),
                      static_cast<int>(std::lround((lo.y() / map_mm_per_px + 0.5 - renderer.y0()) * scale)), w, h);
  cv::Mat coverage;
  const cv::Mat mosaic = renderer.Render(scale, rect, &coverage);
  for (int y = 0; y < h; ++y) {
    cv::Vec3b* row = canvas.ptr<cv::Vec3b>(y);
    for (int x = 0; x < w; ++x) {
      if (!coverage.at<uchar>(y, x)) continue;
      const uchar v = cv::saturate_cast<uchar>(0.85 * mosaic.at<uchar>(y, x));
      row[x] = cv::Vec3b(v, v, v);
    }
  }
  auto px = [&](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround((p.x() - lo.x()) / mm_px)),
                     static_cast<int>(std::lround((p.y() - lo.y()) / mm_px)));
  };
  auto polyline = [&](const std::vector<cv::Point>& pts, const cv::Scalar& colour, int thickness) {
    if (pts.size() >= 2) cv::polylines(canvas, pts, false, colour, thickness, cv::LINE_AA);
  };
  std::vector<cv::Point> path_pts, fused_pts, odo_pts;
  for (const Eigen::Vector2d& p : path.points()) path_pts.push_back(px(p));
  for (const PathSample& p : fused) fused_pts.push_back(px(p.truth.t));
  for (const PathSample& p : odometry_only) odo_pts.push_back(px(p.truth.t));
  const cv::Scalar white(255, 255, 255), green(60, 220, 60), red(60, 60, 255), yellow(0, 220, 255);
  polyline(odo_pts, red, 2);
  polyline(path_pts, white, 3);
  polyline(fused_pts, green, 1);
  for (const PathSample& p : fused) {
    if (p.frame < 0 || p.mode == TrackMode::kTracked) continue;
    cv::circle(canvas, px(p.truth.t), 4, p.mode == TrackMode::kLost ? red : yellow, 1, cv::LINE_AA);
  }
  const double font = 0.45;
  // The legend, in a strip under the map.
  cv::rectangle(canvas, cv::Rect(0, h, canvas.cols, legend_h), cv::Scalar(0, 0, 0), cv::FILLED);
  int x = 8;
  for (const auto& [label, colour] : {std::make_pair("path", white), std::make_pair("on fixes + odometry", green),
                                      std::make_pair("on odometry alone", red), std::make_pair("o global", yellow),
                                      std::make_pair("o lost", red)}) {
    cv::putText(canvas, label, cv::Point(x, h + 19), cv::FONT_HERSHEY_SIMPLEX, font, colour, 1, cv::LINE_AA);
    int baseline = 0;
    x += cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, font, 1, &baseline).width + 16;
  }
  // Scale bar: 100 mm.
  const int bar = static_cast<int>(std::lround(100.0 / mm_px));
  cv::line(canvas, cv::Point(w - bar - 16, h - 16), cv::Point(w - 16, h - 16), white, 2);
  cv::putText(canvas, "100 mm", cv::Point(w - bar - 16, h - 22), cv::FONT_HERSHEY_SIMPLEX, font, white, 1,
              cv::LINE_AA);

  // The chart: |cross-track error| in mm, log scale 0.01 to 1000, against time.
  const int top = h + legend_h;
  const cv::Rect chart(60, top + 20, canvas.cols - 80, chart_h - 50);
  cv::rectangle(canvas, cv::Rect(0, top, canvas.cols, chart_h), cv::Scalar(255, 255, 255), cv::FILLED);
  const double t_max = std::max(fused.empty() ? 1.0 : fused.back().time_s,
                                odometry_only.empty() ? 1.0 : odometry_only.back().time_s);
  auto chart_pt = [&](double t, double e) {
    const double l = std::clamp(std::log10(std::max(std::abs(e), 1e-2)), -2.0, 3.0);
    return cv::Point(chart.x + static_cast<int>(std::lround(chart.width * t / t_max)),
                     chart.y + static_cast<int>(std::lround(chart.height * (3.0 - l) / 5.0)));
  };
  const cv::Scalar grey(200, 200, 200), black(0, 0, 0);
  for (int d = -2; d <= 3; ++d) {
    const int y = chart_pt(0, std::pow(10.0, d)).y;
    cv::line(canvas, cv::Point(chart.x, y), cv::Point(chart.x + chart.width, y), grey, 1);
    std::string label = d < 0 ? F(std::pow(10.0, d), -d) : F(std::pow(10.0, d), 0);
    cv::putText(canvas, label, cv::Point(4, y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  }
  cv::putText(canvas, "|cross-track error| mm, 0 to " + F(t_max, 1) + " s",
              cv::Point(chart.x, top + chart_h - 12), cv::FONT_HERSHEY_SIMPLEX, font, black, 1, cv::LINE_AA);
  const cv::Scalar dark_green(0, 150, 0), dark_red(0, 0, 200);
  for (const auto& [run, colour] : {std::make_pair(&odometry_only, dark_red), std::make_pair(&fused, dark_green)}) {
    std::vector<cv::Point> pts;
    for (const PathSample& p : *run) pts.push_back(chart_pt(p.time_s, p.cross_track_mm));
    if (pts.size() >= 2) cv::polylines(canvas, pts, false, colour, 1, cv::LINE_AA);
  }
  return canvas;
}

}  // namespace

PathSimSummary RunPathSimStage(const PathSimOptions& options, const StageProgress& progress) {
  if (!options.Check()) throw UsageError("simulate-path: invalid options (see message above)");
  PathSimSummary summary;
  RobotPath path;
  SynthOptions ground;
  PlacePath(options, &path, &ground);
  ground.threads = options.threads;
  summary.path_length_mm = path.length_mm();
  summary.area_width_mm = ground.area_width_m * 1000.0;
  summary.area_height_mm = ground.area_height_m * 1000.0;
  if (!options.path.empty() && options.path != "figure-eight" && options.path != "lawn-mower") {
    for (const char* name : {"truth.csv", "fused.csv", "odometry.csv", "cross_track.csv", "summary.json",
                             "summary.txt", "paths.png"})
      RefuseOutputIsInput((fs::path(options.out) / name).string(), {options.path}, "simulate-path");
  }

  // The map: a database sweep over the ground, its features, a database from the truth poses.
  const auto map_start = std::chrono::steady_clock::now();
  const std::string map_dir = options.map_dir.empty() ? (fs::path(options.out) / "map").string() : options.map_dir;
  const std::string key_path = map_dir + "/map.txt", db_path = map_dir + "/work/map.mgpsdb";
  const std::string key = MapKey(ground);
  summary.map_reused = options.reuse_map && fs::exists(db_path) && fs::exists(key_path) &&
                       ReadFileBytes(key_path) == key;
  if (!summary.map_reused) {
    fs::remove(key_path);
    SynthOptions map = ground;
    map.session = "database";
    if (fs::exists(map_dir + "/db/frames.csv")) fs::remove(map_dir + "/db/frames.csv");
    GenerateCapture(map, map_dir + "/db", progress.Loop("map frames rendered"));
    FeatureStageOptions f;
    f.capture = map_dir + "/db";
    f.work = map_dir + "/work";
    f.threads = options.threads;
    RunFeatureStage(f, NestedProgress(progress, "map features: "));
    BuildDbStageOptions b;
    b.capture = map_dir + "/db";
    b.work = map_dir + "/work";
    b.poses = "truth";
    b.db.threads = options.threads;
    RunBuildDbStage(b, NestedProgress(progress, "map database: "));
    WriteFileAtomic(key_path, key);
  }
  summary.map_frames = ReadCapture(map_dir + "/db").frames.size();
  const MapDatabase db = ReadMapDatabase(db_path);
  LocateOptions lo;
  if (db.sift) lo.sift = *db.sift;
  const Localizer localizer(db, lo);
  summary.map_seconds = Seconds(map_start);

  // The two runs: on fixes and odometry, and on odometry alone.
  const auto drive_start = std::chrono::steady_clock::now();
  const std::vector<PathSample> fused = DrivePath(options, path, ground, &localizer, progress.Loop("control steps"));
  const std::vector<PathSample> odometry_only = DrivePath(options, path, ground, nullptr);
  summary.drive_seconds = Seconds(drive_start);
  summary.fused = SummarizeCrossTrack(fused);
  summary.odometry_only = SummarizeCrossTrack(odometry_only);
  double fix2 = 0;
  size_t fixes = 0;
  for (const PathSample& p : fused) {
    if (p.frame < 0) continue;
    ++summary.frames;
    if (p.mode == TrackMode::kLost) {
      ++summary.lost;
      continue;
    }
    (p.mode == TrackMode::kTracked ? summary.tracked : summary.global)++;
    const double e = (p.estimate.t - p.truth.t).norm();
    fix2 += e * e;
    ++fixes;
    summary.fix_error_max_mm = std::max(summary.fix_error_max_mm, e);
  }
  summary.fix_error_rms_mm = fixes ? std::sqrt(fix2 / fixes) : 0.0;

  // The outputs.
  const fs::path out(options.out);
  std::string truth_csv = "time_s,x_mm,y_mm,theta_rad\n";
  std::string fused_csv = "time_s,x_mm,y_mm,theta_rad,frame,mode\n";
  std::string odometry_csv = "time_s,x_mm,y_mm,theta_rad,true_x_mm,true_y_mm,true_theta_rad\n";
  std::string cross_csv = "run,time_s,s_mm,cross_track_mm\n";
  for (const PathSample& p : fused) {
    truth_csv += F(p.time_s, 3) + "," + PoseColumns(p.truth) + "\n";
    fused_csv += F(p.time_s, 3) + "," + PoseColumns(p.estimate) + "," + std::to_string(p.frame) + "," +
                 (p.frame < 0 ? "odometry" : TrackModeName(p.mode)) + "\n";
    cross_csv += "fused," + F(p.time_s, 3) + "," + F(p.s_mm, 2) + "," + F(p.cross_track_mm, 4) + "\n";
  }
  for (const PathSample& p : odometry_only) {
    odometry_csv += F(p.time_s, 3) + "," + PoseColumns(p.estimate) + "," + PoseColumns(p.truth) + "\n";
    cross_csv += "odometry," + F(p.time_s, 3) + "," + F(p.s_mm, 2) + "," + F(p.cross_track_mm, 4) + "\n";
  }
  WriteFileAtomic((out / "truth.csv").string(), truth_csv);
  WriteFileAtomic((out / "fused.csv").string(), fused_csv);
  WriteFileAtomic((out / "odometry.csv").string(), odometry_csv);
  WriteFileAtomic((out / "cross_track.csv").string(), cross_csv);
  std::vector<uchar> png;
  cv::imencode(".png", PlotPaths(options, ground, map_dir + "/db", path, fused, odometry_only), png);
  WriteFileAtomic((out / "paths.png").string(), std::string(png.begin(), png.end()));

  auto stats = [](const CrossTrackStats& s) {
    return nlohmann::ordered_json{{"rms_mm", std::round(s.rms_mm * 1e4) / 1e4},
                                  {"max_mm", std::round(s.max_mm * 1e4) / 1e4},
                                  {"final_mm", std::round(s.final_mm * 1e4) / 1e4},
                                  {"duration_s", std::round(s.duration_s * 1e3) / 1e3},
                                  {"steps", s.steps}};
  };
  nlohmann::ordered_json j;
  j["path"] = options.path;
  j["path_length_mm"] = std::round(summary.path_length_mm * 100) / 100;
  j["ground"] = {{"texture", ground.photo.empty() ? ground.texture : "photo"},
                 {"width_mm", std::round(summary.area_width_mm * 100) / 100},
                 {"height_mm", std::round(summary.area_height_mm * 100) / 100},
                 {"map_frames", summary.map_frames},
                 {"hard_day", ground.test.hard.Any()}};
  j["camera"] = {{"width", ground.width}, {"height", ground.height}, {"mm_per_px", ground.mm_per_px},
                 {"rate_hz", options.camera_rate_hz}};
  j["frames"] = summary.frames;
  j["modes"] = {{"tracked", summary.tracked}, {"global", summary.global}, {"lost", summary.lost}};
  j["fix_error_rms_mm"] = std::round(summary.fix_error_rms_mm * 1e4) / 1e4;
  j["fix_error_max_mm"] = std::round(summary.fix_error_max_mm * 1e4) / 1e4;
  j["cross_track"] = {{"fused", stats(summary.fused)}, {"odometry_only", stats(summary.odometry_only)}};
  WriteFileAtomic((out / "summary.json").string(), j.dump(2) + "\n");
  std::ostringstream text;
  text << "# simulate-path: " << options.path << ", " << F(summary.path_length_mm / 1000.0, 2) << " m on "
       << F(summary.area_width_mm / 1000.0, 2) << " x " << F(summary.area_height_mm / 1000.0, 2) << " m of "
       << (ground.photo.empty() ? ground.texture : "photo") << (ground.test.hard.Any() ? " (hard day)" : "") << "\n"
       << "camera frames " << summary.frames << ": tracked " << summary.tracked << ", global " << summary.global
       << ", lost " << summary.lost << "; fix error RMS " << F(summary.fix_error_rms_mm, 3) << " mm, max "
       << F(summary.fix_error_max_mm, 3) << " mm\n"
       << "run            cross-track RMS mm   max mm   final mm   duration s\n"
       << "fused          " << F(summary.fused.rms_mm, 3) << "   " << F(summary.fused.max_mm, 3) << "   "
       << F(summary.fused.final_mm, 3) << "   " << F(summary.fused.duration_s, 2) << "\n"
       << "odometry only  " << F(summary.odometry_only.rms_mm, 3) << "   " << F(summary.odometry_only.max_mm, 3)
       << "   " << F(summary.odometry_only.final_mm, 3) << "   " << F(summary.odometry_only.duration_s, 2) << "\n";
  WriteFileAtomic((out / "summary.txt").string(), text.str());
  return summary;
}

}  // namespace mgps
