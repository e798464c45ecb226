// The path-following simulation (simulation/path_sim.h): the path, the robot and its odometry,
// pure pursuit with a perfect pose, and a short run on a small map where the mgps fixes keep the
// robot on the path far better than the drifting odometry alone.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/csv.h"
#include "core/error.h"
#include "simulation/path_sim.h"
#include "simulation/robot.h"
#include "simulation/robot_path.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// Drives the path with a perfect pose (no slip) and returns the largest |cross-track error| after
// the first skip_mm of the path, and the arc length reached.
double FollowPerfectly(const RobotPath& path, const Rigid2& start, double skip_mm, double* reached_mm) {
  DifferentialDriveOptions d;
  d.slip_noise = 0;
  DifferentialDrive robot(d, start, 1);
  PurePursuitOptions po;
  PurePursuit pursuit(path, po);
  const double dt = 0.02;
  double worst = 0, s = 0;
  for (int k = 0; k < 100000; ++k) {
    const DriveCommand c = pursuit.Steer(robot.ground_from_robot());
    if (pursuit.finished()) break;
    robot.Step(c.v_mm_s, c.omega, dt);
    const RobotPath::Projection p = path.Project(robot.ground_from_robot().t, s - 100, s + 300);
    s = p.s_mm;
    if (s > skip_mm) worst = std::max(worst, std::abs(p.offset_mm));
  }
  *reached_mm = s;
  return worst;
}

TEST(RobotPath, GeneratedPathsHaveTheirLengthAndProjectWithASide) {
  const RobotPath eight = RobotPath::FigureEight(300, 20000);
  EXPECT_NEAR(eight.length_mm(), 20000, 1.0);
  Eigen::Vector2d lo, hi;
  eight.Bounds(&lo, &hi);
  EXPECT_NEAR(hi.x() - lo.x(), 1200, 1.0);
  EXPECT_NEAR(hi.y() - lo.y(), 600, 1.0);
  // One lap (4 pi R) comes back to the start, the crossing.
  EXPECT_LT((eight.PointAt(4 * M_PI * 300) - eight.PointAt(0)).norm(), 1.0);
  const RobotPath mower = RobotPath::LawnMower(1000, 200, 5000);
  EXPECT_NEAR(mower.length_mm(), 5000, 1.0);
  const RobotPath line({Eigen::Vector2d(0, 0), Eigen::Vector2d(100, 0)});
  // +y (down) is the right-hand side when driving along +x.
  EXPECT_NEAR(line.Project(Eigen::Vector2d(50, 3), 0, 100).offset_mm, 3.0, 1e-12);
  EXPECT_NEAR(line.Project(Eigen::Vector2d(50, -2), 0, 100).offset_mm, -2.0, 1e-12);
  EXPECT_NEAR(line.Project(Eigen::Vector2d(50, -2), 0, 100).s_mm, 50.0, 1e-12);
  EXPECT_THROW(RobotPath({Eigen::Vector2d(1, 1), Eigen::Vector2d(1, 1)}), std::invalid_argument);
}

TEST(RobotPath, AWaypointFileIsReadOrRefusedNamingIt) {
  const fs::path dir = ::mgps::testing::FreshTempDir("robot_path");
  const std::string good = (dir / "good.csv").string(), bad = (dir / "bad.csv").string();
  std::ofstream(good) << "x_mm,y_mm\n100,100\n300,100\n300,250\n";
  std::ofstream(bad) << "x_mm,y_mm\n100,100\n300,oops\n";
  const RobotPath p = RobotPath::ReadCsv(good);
  EXPECT_NEAR(p.length_mm(), 350, 1e-9);
  try {
    RobotPath::ReadCsv(bad);
    FAIL() << "a bad number was read";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.csv"), std::string::npos) << e.what();
  }
  EXPECT_THROW(RobotPath::ReadCsv((dir / "missing.csv").string()), FileError);
  fs::remove_all(dir);
}

TEST(PurePursuit, FollowsAStraightPathFromAnOffsetStart) {
  const RobotPath line({Eigen::Vector2d(0, 0), Eigen::Vector2d(3000, 0)});
  double reached = 0;
  // Starts 30 mm off the path, turned 10 degrees away from it.
  const double worst = FollowPerfectly(line, Rigid2(-0.17, 0, 30), 1000, &reached);
  EXPECT_LT(worst, 0.5) << "still off the line after 1 m";
  EXPECT_GT(reached, 2900);
}

TEST(PurePursuit, FollowsACurvedPathWithAPerfectPose) {
  const RobotPath eight = RobotPath::FigureEight(300, 8000);
  double reached = 0;
  const double worst = FollowPerfectly(eight, Rigid2(M_PI / 2, eight.PointAt(0)), 0, &reached);
  EXPECT_LT(worst, 3.0) << "figure-eight of radius 300 mm";
  EXPECT_GT(reached, 7900);
}

TEST(WheelOdometry, WithoutErrorsItReproducesTheTruth) {
  DifferentialDriveOptions d;
  d.slip_noise = 0.01;  // the truth slips; a perfect encoder sees it
  const Rigid2 start(0.3, 100, 200);
  DifferentialDrive robot(d, start, 3);
  WheelOdometryOptions perfect;
  perfect.left_scale_error = perfect.right_scale_error = 0;
  perfect.heading_bias_rad_per_m = 0;
  perfect.noise = 0;
  WheelOdometry odometry(perfect, d.wheel_base_mm, start, 4);
  WheelOdometry drifting(WheelOdometryOptions(), d.wheel_base_mm, start, 4);
  for (int k = 0; k < 2000; ++k) {
    const WheelTravel w = robot.Step(400, 1.5 * std::sin(0.01 * k), 0.02);
    odometry.Integrate(w);
    drifting.Integrate(w);
  }
  const Rigid2& truth = robot.ground_from_robot();
  EXPECT_GT((truth.t - start.t).norm(), 1000) << "the robot moved";
  EXPECT_LT((odometry.ground_from_robot().t - truth.t).norm(), 1e-6);
  EXPECT_LT(AngleDistance(odometry.ground_from_robot().theta, truth.theta), 1e-9);
  // The default odometry (1.5-2 % scale errors, a heading bias) drifts over those 16 m.
  EXPECT_GT((drifting.ground_from_robot().t - truth.t).norm(), 50.0);
  EXPECT_NEAR(ArcMotion(10, 0).t.x(), 10, 1e-12);
  EXPECT_NEAR(ArcMotion(M_PI * 50, M_PI).t.y(), 100, 1e-9) << "a half circle of radius 50 turning to +y";
}

TEST(PathSim, OptionsAreChecked) {
  PathSimOptions o;
  EXPECT_FALSE(o.Check()) << "no output folder";
  o.out = "x";
  EXPECT_TRUE(o.Check());
  o.camera_rate_hz = 0;
  EXPECT_FALSE(o.Check());
  o.camera_rate_hz = 10;
  o.odometry.noise = -1;
  EXPECT_FALSE(o.Check());
}

TEST(PathSim, TheCommandExplainsItselfAndRefusesABadWaypointFile) {
  const ::mgps::testing::RunResult help = ::mgps::testing::RunMgps("simulate-path --help");
  EXPECT_EQ(help.exit_code, 0);
  for (const char* flag : {"--path", "--hard-day", "--left-scale-error", "--lookahead-mm", "--map"})
    EXPECT_NE(help.output.find(flag), std::string::npos) << flag;
  const fs::path dir = ::mgps::testing::FreshTempDir("path_sim_cli");
  const std::string bad = (dir / "waypoints.csv").string();
  std::ofstream(bad) << "x_mm,y_mm\n100,100\n300,abc\n";
  const ::mgps::testing::RunResult r =
      ::mgps::testing::RunMgps("simulate-path --out " + (dir / "out").string() + " --path " + bad);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("waypoints.csv:3"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "out" / "summary.json"));
  fs::remove_all(dir);
}

// A short run on a small map: a 1 m figure-eight of 320 x 256 frames.
TEST(PathSim, FixesKeepTheRobotOnThePathWhereOdometryDrifts) {
  const fs::path dir = ::mgps::testing::FreshTempDir("path_sim");
  PathSimOptions o;
  o.out = (dir / "run").string();
  o.length_m = 1.0;
  o.figure_eight_radius_mm = 70;
  o.ground.width = 320;
  o.ground.height = 256;
  o.ground.seed = 5;
  o.ground.supersample = 1;
  o.margin_mm = 5;
  o.pursuit.speed_mm_s = 150;
  o.pursuit.lookahead_mm = 40;
  // A robot with a worse odometry than the default, so that 1 m shows its drift.
  o.odometry.left_scale_error = 0.03;
  o.odometry.right_scale_error = 0.01;
  o.threads = 2;
  const PathSimSummary s = RunPathSimStage(o);
  EXPECT_NEAR(s.path_length_mm, 1000, 1.0);
  EXPECT_GE(s.frames, 60u);
  EXPECT_GE(s.tracked + s.global, s.frames - 2) << "fixes for nearly every frame";
  EXPECT_LT(s.fix_error_rms_mm, 0.5);
  EXPECT_LT(s.fused.rms_mm, 3.0);
  EXPECT_GT(s.odometry_only.rms_mm, 3 * s.fused.rms_mm)
      << "fused " << s.fused.rms_mm << " mm, odometry only " << s.odometry_only.rms_mm << " mm";
  for (const char* name : {"truth.csv", "fused.csv", "odometry.csv", "cross_track.csv", "summary.json", "summary.txt",
                           "paths.png"})
    EXPECT_TRUE(fs::exists(fs::path(o.out) / name)) << name;
  const CsvTable fused = CsvTable::Read(o.out + "/fused.csv", "time_s");
  fused.Require({"time_s", "x_mm", "y_mm", "theta_rad", "frame", "mode"}, "fused.csv");
  EXPECT_EQ(fused.rows().size(), s.fused.steps);
  // Again on one thread, reusing the map: the same bytes.
  auto read = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  const std::string before = read(fs::path(o.out) / "fused.csv"), figure = read(fs::path(o.out) / "paths.png");
  // The figure draws over the map's mosaic: ground texture where the map is, not a flat fill.
  const cv::Mat plot = cv::imread((fs::path(o.out) / "paths.png").string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(plot.empty());
  cv::Scalar mean, spread;
  cv::meanStdDev(plot(cv::Rect(plot.cols / 4, 10, plot.cols / 2, 40)), mean, spread);
  EXPECT_GT(spread[0], 5.0) << "no ground texture under the paths";
  o.threads = 1;
  const PathSimSummary again = RunPathSimStage(o);
  EXPECT_TRUE(again.map_reused);
  EXPECT_EQ(read(fs::path(o.out) / "fused.csv"), before);
  EXPECT_EQ(read(fs::path(o.out) / "paths.png"), figure) << "the figure depends on the thread count";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mgps
