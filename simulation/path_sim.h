// `mgps simulate-path`: the paper's robot application, simulated (docs/tracking.md, "Following a
// path"). A differential-drive robot (robot.h) with drifting wheel odometry drives a path over a
// synthetic ground whose map database is built from the truth poses; its downward camera's
// frames are rendered from the same ground on another day (the synthetic test day, optionally
// with the hard-day conditions), localized by the Tracker (database/tracker.h) at camera rate
// with the odometry's motion as its prediction, and the robot steers by pure pursuit on the
// fused estimate: a fix replaces the estimate, the odometry dead-reckons between fixes and
// while lost. The same robot (same noise streams) also drives the path on odometry alone, for
// the drift the fixes replace. Cross-track error is the true robot's distance from the path.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/progress.h"
#include "core/rigid2.h"
#include "database/localizer.h"
#include "database/tracker.h"
#include "simulation/robot.h"
#include "simulation/robot_path.h"
#include "simulation/synth.h"

namespace mgps {

// The ground and camera simulate-path uses unless told otherwise: 640 x 480 frames at 0.16 mm
// per pixel (a 102 x 77 mm footprint), the asphalt family; the area is set from the path.
SynthOptions PathSimGround();

struct PathSimOptions {
  // Output folder: truth.csv, fused.csv, odometry.csv, cross_track.csv, summary.json,
  // summary.txt, paths.png, and map/ (the map's capture, features and map.mgpsdb; see map_dir).
  std::string out;
  // The path: "figure-eight", "lawn-mower" (generated, length_m long) or a CSV file of
  // waypoints (columns x_mm,y_mm in ground mm; the ground starts at 0,0, so keep the waypoints
  // at least half a frame diagonal plus margin_mm from it).
  std::string path = "figure-eight";
  // Length of a generated path, m.
  double length_m = 20.0;
  // Figure-eight: radius of its two circles, mm.
  double figure_eight_radius_mm = 300.0;
  // Lawn-mower: row length and spacing between rows (the turns are half circles), mm.
  double row_length_mm = 1000.0;
  double row_spacing_mm = 200.0;
  // Ground and camera of the map and of the robot's frames: texture or photo, ground seed,
  // frame size, mm per pixel, camera effects, the test day (wear, leaves, exposure) and its
  // hard-day conditions (ground.test.hard). The area is set from the path's extent.
  SynthOptions ground = PathSimGround();
  // Mapped ground beyond half a frame diagonal around the path, mm.
  double margin_mm = 20.0;
  // Camera frames per second, and control steps (odometry, steering) per camera frame.
  double camera_rate_hz = 10.0;
  int control_steps_per_frame = 5;
  // Hard day: the camera height changes every this many frames (synth's height per run).
  int hard_day_run_frames = 50;
  // The true robot (wheel base, slip), its wheel odometry (scale errors, heading bias, noise),
  // its controller (look-ahead, speed) and the tracker that gives the fixes.
  DifferentialDriveOptions drive;
  WheelOdometryOptions odometry;
  PurePursuitOptions pursuit;
  TrackOptions tracking;
  // Seed of the wheel slip, the encoder noise and the camera's noise and exposure (the ground's
  // is ground.seed).
  uint64_t seed = 1;
  // Folder of the map: its database capture (db/), work folder (work/, with map.mgpsdb) and
  // map.txt, the settings it was built with (empty = OUT/map). Runs that differ only in the
  // robot's day (e.g. --hard-day), its odometry or its path within the same ground can share it.
  std::string map_dir;
  // Reuse the map when its map.txt says it was built with the same ground, camera and database
  // settings (else it is built again).
  bool reuse_map = true;
  // Threads for the map (rendering, features, database) and for rendering frames (0 = all).
  int threads = 0;
  // Ground mm per pixel of paths.png (made coarser when the trajectories spread far).
  double plot_mm_per_px = 2.0;

  bool Check() const;
};

// One control step of a run, at its start (after the step's camera fix, if any).
struct PathSample {
  double time_s = 0;
  // The true pose and the one the robot steers by (ground mm): the fused estimate, or the
  // dead-reckoned one on odometry alone.
  Rigid2 truth;
  Rigid2 estimate;
  // The true pose's arc length along the path and signed cross-track error, mm.
  double s_mm = 0;
  double cross_track_mm = 0;
  // The camera frame of this step (-1: none) and how the tracker placed it.
  int frame = -1;
  TrackMode mode = TrackMode::kLost;
};

// The path in ground mm, placed with margin on the ground (a generated path's bounding box
// starts at half a frame diagonal plus margin_mm), and the ground's options with its area
// covering the path. Throws FileError for a bad waypoint file, UsageError for waypoints too near
// the ground's origin or an area over 25 m^2.
void PlacePath(const PathSimOptions& options, RobotPath* path, SynthOptions* ground);

// Drives the path. With a localizer, each camera frame is rendered from the ground (ground
// options of PlacePath, the test day) and tracked, and the robot steers by the fused estimate;
// without, it steers by the odometry alone. Stops at the path's end, or after three times the
// time the path takes at speed. progress counts control steps against that estimate.
std::vector<PathSample> DrivePath(const PathSimOptions& options, const RobotPath& path, const SynthOptions& ground,
                                  const Localizer* localizer, const ProgressCallback& progress = nullptr);

// Cross-track error of a run: RMS, largest absolute value and the last value, mm.
struct CrossTrackStats {
  double rms_mm = 0;
  double max_mm = 0;
  double final_mm = 0;
  double duration_s = 0;
  size_t steps = 0;
};
CrossTrackStats SummarizeCrossTrack(const std::vector<PathSample>& run);

struct PathSimSummary {
  double path_length_mm = 0;
  double area_width_mm = 0;
  double area_height_mm = 0;
  size_t map_frames = 0;
  bool map_reused = false;
  // Camera frames of the fused run and how the tracker placed them.
  size_t frames = 0;
  size_t tracked = 0;
  size_t global = 0;
  size_t lost = 0;
  // Position error of the fixes against the truth, mm.
  double fix_error_rms_mm = 0;
  double fix_error_max_mm = 0;
  CrossTrackStats fused;
  CrossTrackStats odometry_only;
  // Wall time of building the map and of the two runs, s (printed, not written to the files,
  // which are the same for any thread count).
  double map_seconds = 0;
  double drive_seconds = 0;
};

// Builds (or reuses) the map, drives both runs and writes the outputs (each file atomically).
// progress: loops "map frames rendered", the features stage's as "map features: ...", the
// build-db stage's as "map database: ...", and the fused run's "control steps". Throws
// UsageError for bad options, FileError for a bad waypoint file or unwritable output.
PathSimSummary RunPathSimStage(const PathSimOptions& options, const StageProgress& progress = {});

}  // namespace mgps
