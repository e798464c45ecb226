// Tracking a sequence: tracked poses are right, a turn or a jump of the camera falls back to
// global localization, and a kidnapped camera is never tracked at its old place.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/csv.h"
#include "core/deblur.h"
#include "core/error.h"
#include "core/image_io.h"
#include "database/stages.h"
#include "database/tracker.h"
#include "simulation/synth.h"
#include "tests/database/small_map.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class Tracking : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() / ("mgps_tracking_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    SynthOptions o = ::mgps::testing::SmallMapOptions("asphalt", 0.2, 9, 40);
    o.test.step_mm = 12;  // a camera at rate: consecutive frames overlap by most of a frame
    ::mgps::testing::MakeSmallMap(dir_->string(), o);
    db_ = new MapDatabase(ReadMapDatabase(D("work/map.mgpsdb")));
    test_ = new Capture(ReadCapture(D("test")));
    LocateOptions lo;
    lo.sift = *db_->sift;
    localizer_ = new Localizer(*db_, lo);
    for (const FrameRecord& f : test_->frames)
      features_.push_back(QueryFeatures(ReadGrayImage(test_->ImagePath(f)), lo.sift, &test_->info.camera));
  }
  static void TearDownTestSuite() {
    delete localizer_;
    delete test_;
    delete db_;
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string D(const std::string& name) { return (*dir_ / name).string(); }
  // Error at the frame centre against the truth, px.
  static double Error(const Rigid2& pose, size_t k) {
    const FrameRecord& f = test_->frames[k];
    const Eigen::Vector2d c(0.5 * (test_->info.camera.width - 1), 0.5 * (test_->info.camera.height - 1));
    return (pose * c - Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t) * c).norm();
  }
  static cv::Size Size() { return cv::Size(test_->info.camera.width, test_->info.camera.height); }

  static fs::path* dir_;
  static MapDatabase* db_;
  static Capture* test_;
  static Localizer* localizer_;
  static std::vector<FeatureSet> features_;
};
fs::path* Tracking::dir_ = nullptr;
MapDatabase* Tracking::db_ = nullptr;
Capture* Tracking::test_ = nullptr;
Localizer* Tracking::localizer_ = nullptr;
std::vector<FeatureSet> Tracking::features_;

TEST_F(Tracking, ASequenceIsMostlyTrackedAndNeverWrong) {
  Tracker tracker(*localizer_, TrackOptions());
  std::map<TrackMode, int> modes;
  int posed = 0;
  for (size_t k = 0; k < features_.size(); ++k) {
    const TrackResult r = tracker.Track(features_[k], Size());
    ++modes[r.mode];
    if (r.mode == TrackMode::kLost) continue;
    ++posed;
    EXPECT_LE(Error(r.locate.map_from_frame, k), 30.0) << "frame " << k << " " << TrackModeName(r.mode);
  }
  EXPECT_EQ(modes[TrackMode::kGlobal] >= 1, true) << "the first frame has no prediction";
  EXPECT_GE(posed, static_cast<int>(features_.size()) - 2);
  EXPECT_GE(modes[TrackMode::kTracked], static_cast<int>(features_.size()) / 2)
      << modes[TrackMode::kTracked] << " tracked, " << modes[TrackMode::kGlobal] << " global";
  std::cout << "tracking: " << modes[TrackMode::kTracked] << " tracked, " << modes[TrackMode::kGlobal] << " global, "
            << modes[TrackMode::kLost] << " lost of " << features_.size() << "\n";
}

TEST_F(Tracking, AKidnappedCameraIsNotTrackedAtItsOldPlace) {
  // Frames 0-14, then a jump to frame 30 onwards (the truth jumps; the prediction does not).
  std::vector<size_t> order;
  for (size_t k = 0; k < 15; ++k) order.push_back(k);
  size_t far = 30;
  for (size_t k = 20; k < features_.size(); ++k) {
    const FrameRecord& a = test_->frames[14];
    const FrameRecord& b = test_->frames[k];
    if ((a.truth_map_from_frame.t - b.truth_map_from_frame.t).norm() > 600) {
      far = k;
      break;
    }
  }
  ASSERT_LT(far + 5, features_.size()) << "no frame far enough from frame 14";
  for (size_t k = far; k < far + 5; ++k) order.push_back(k);
  Tracker tracker(*localizer_, TrackOptions());
  for (size_t n = 0; n < order.size(); ++n) {
    const size_t k = order[n];
    const TrackResult r = tracker.Track(features_[k], Size());
    if (n == 15) {
      EXPECT_NE(r.mode, TrackMode::kTracked) << "the frame after the jump was tracked";
    }
    if (r.mode != TrackMode::kLost) {
      EXPECT_LE(Error(r.locate.map_from_frame, k), 30.0) << "frame " << k;
    }
    if (n == 17) {
      EXPECT_NE(r.mode, TrackMode::kLost) << "not recovered within 2 frames of the jump";
    }
  }
  // Without the fallback, the jump is lost rather than wrong.
  TrackOptions no_fallback;
  no_fallback.global_fallback = false;
  Tracker strict(*localizer_, no_fallback);
  EXPECT_EQ(strict.Track(features_[0], Size()).mode, TrackMode::kLost) << "no prediction, no fallback";
}

TEST_F(Tracking, OdometryMovesThePrediction) {
  Tracker tracker(*localizer_, TrackOptions());
  const TrackResult first = tracker.Track(features_[0], Size());
  ASSERT_NE(first.mode, TrackMode::kLost);
  const Rigid2 step(0.1, 5, -3);
  const std::optional<Rigid2> p = tracker.Prediction(&step);
  ASSERT_TRUE(p.has_value());
  const Rigid2 expected = first.locate.map_from_frame * step;
  EXPECT_NEAR(p->theta, expected.theta, 1e-12);
  EXPECT_LT((p->t - expected.t).norm(), 1e-9);
  TrackOptions bad;
  bad.gate.deg = 0;
  EXPECT_FALSE(bad.Check());
}

TEST_F(Tracking, WheelOdometryFromTheTruthTracksThroughTheTurns) {
  // The odometry a perfect wheel encoder gives: each frame centre's motion in the previous
  // frame's axes, and the turn.
  const CameraModel& cam = test_->info.camera;
  const Eigen::Vector2d c(0.5 * (cam.width - 1), 0.5 * (cam.height - 1));
  const std::string path = D("odometry.csv");
  {
    std::ofstream out(path);
    out << "timestamp_us,dx_mm,dy_mm,dtheta_rad\n" << std::setprecision(12);
    for (size_t k = 1; k < test_->frames.size(); ++k) {
      const Rigid2& a = test_->frames[k - 1].truth_map_from_frame;
      const Rigid2& b = test_->frames[k].truth_map_from_frame;
      const Eigen::Vector2d d = a.Inverse() * (b * c) - c;
      out << test_->frames[k].timestamp_us << "," << d.x() * cam.mm_per_px << "," << d.y() * cam.mm_per_px << ","
          << std::remainder(b.theta - a.theta, 2 * M_PI) << "\n";
    }
  }
  const std::map<int64_t, Rigid2> odometry = ReadOdometry(path, cam.mm_per_px, cam.width, cam.height);
  ASSERT_EQ(odometry.size(), test_->frames.size() - 1);
  const Rigid2 truth = test_->frames[0].truth_map_from_frame.Inverse() * test_->frames[1].truth_map_from_frame;
  const Rigid2& read = odometry.at(test_->frames[1].timestamp_us);
  EXPECT_LT((read * c - truth * c).norm(), 1e-6);
  EXPECT_NEAR(AngleDistance(read.theta, truth.theta), 0.0, 1e-9);

  LocateStageOptions o;
  o.db = D("work/map.mgpsdb");
  o.capture = D("test");
  o.track = true;
  o.out = D("plain.csv");
  const LocateStageSummary plain = RunLocateStage(o);
  o.odometry = path;
  o.out = D("odometry-track.csv");
  const LocateStageSummary with = RunLocateStage(o);
  EXPECT_EQ(with.wrong_localized, 0u);
  EXPECT_GE(with.tracked, plain.tracked);
  EXPECT_EQ(with.tracked + 1, with.queries) << "only the first frame is global";
  // A repeated timestamp is refused with its line.
  std::ofstream(path, std::ios::app) << test_->frames[1].timestamp_us << ",0,0,0\n";
  EXPECT_THROW(ReadOdometry(path, cam.mm_per_px, cam.width, cam.height), FileError);
}

// Frames are searched first on a window of the frame sized by the last frame's inliers; where the
// window does not localize the frame (here its centre is covered), the whole frame does.
TEST_F(Tracking, AWindowOfTheFrameIsSearchedFirstAndTheWholeFrameWhenItFails) {
  const CameraModel& cam = test_->info.camera;
  std::vector<cv::Mat> images;
  for (const FrameRecord& f : test_->frames) images.push_back(ReadGrayImage(test_->ImagePath(f)));
  // Frame 20 with its centre covered by a flat patch of half the frame's sides: a window there
  // sees little ground.
  const size_t covered = 20;
  cv::Mat patch = images[covered].clone();
  patch(cv::Rect(cam.width / 4, cam.height / 4, cam.width / 2, cam.height / 2)).setTo(cv::Scalar(128));
  images[covered] = patch;
  auto run = [&](int target, double growth, std::vector<TrackResult>* out) {
    TrackOptions o;
    o.window.target_inliers = target;
    o.window.min_side_px = 100;
    o.window.second_growth = growth;
    Tracker tracker(*localizer_, o);
    for (size_t k = 0; k < images.size(); ++k) out->push_back(tracker.TrackFrame(images[k], &cam));
  };
  std::vector<TrackResult> windowed, whole, grown;
  run(12, 0, &windowed);
  run(0, 0, &whole);
  run(12, TrackOptions().window.second_growth, &grown);
  int on_window = 0, tracked = 0, tracked_whole = 0;
  for (size_t k = 0; k < images.size(); ++k) {
    const TrackResult& r = windowed[k];
    tracked += r.mode == TrackMode::kTracked;
    tracked_whole += whole[k].mode == TrackMode::kTracked;
    EXPECT_EQ(whole[k].window_share, 1.0);
    if (r.mode == TrackMode::kLost) continue;
    EXPECT_LE(Error(r.locate.map_from_frame, k), 30.0) << "frame " << k << " (" << TrackModeName(r.mode) << ")";
    if (r.mode != TrackMode::kTracked) continue;
    if (r.window_share < 1.0) {
      ++on_window;
      EXPECT_GE(r.window_share, TrackOptions().window.min_share - 1e-9) << k;
    }
  }
  std::cout << "tracked " << tracked << " (" << on_window << " on a window), " << tracked_whole << " on whole frames, of "
            << images.size() << "\n";
  EXPECT_GT(on_window, static_cast<int>(images.size()) / 2);
  EXPECT_GE(tracked, tracked_whole - 1);
  // The covered frame: the window failed, the whole frame gave the tracked pose ...
  EXPECT_EQ(windowed[covered].mode, TrackMode::kTracked);
  EXPECT_EQ(windowed[covered].window_share, 1.0);
  // ... or, with a second window, that one, larger than the first (the frame before had the
  // same evidence as without it, so its first window is the one that failed above).
  EXPECT_EQ(grown[covered].mode, TrackMode::kTracked);
  std::cout << "covered frame: tracked on a share of " << grown[covered].window_share << "\n";
  EXPECT_LE(Error(grown[covered].locate.map_from_frame, covered), 30.0);
  // The frame before the covered one left both runs with the same evidence (earlier frames may
  // differ: where a first window failed, the second run tried a second one).
  ASSERT_EQ(grown[covered - 1].window_share, windowed[covered - 1].window_share);
  ASSERT_EQ(grown[covered - 1].locate.inliers, windowed[covered - 1].locate.inliers);
  EXPECT_GT(grown[covered].window_share, windowed[covered - 1].window_share);
}

TEST_F(Tracking, TheWindowGoesWhereTheMapFeaturesAreEvidence) {
  // The map's features left of a border near the middle frame flagged as a pattern the map
  // holds twice (no evidence): a frame just left of that border is searched on a window right
  // of its centre.
  const size_t middle = test_->frames.size() / 2;
  const Eigen::Vector2d c(0.5 * (test_->info.camera.width - 1), 0.5 * (test_->info.camera.height - 1));
  // (The sequence turns back at its middle frame: the border a fifth of a frame right of it.)
  const double border = (test_->frames[middle].truth_map_from_frame * c).x() + 0.2 * test_->info.camera.width;
  MapDatabase db = *db_;
  db.repeated.assign(db.features.size(), 0);
  for (size_t k = 0; k < db.features.size(); ++k) db.repeated[k] = db.features[k].x < border;
  LocateOptions lo;
  lo.sift = *db.sift;
  const Localizer localizer(db, lo);
  TrackOptions o;
  o.window.target_inliers = 12;
  o.window.min_side_px = 100;
  Tracker tracker(localizer, o);
  int over_border = 0, right_of_centre = 0;
  for (size_t k = 0; k < test_->frames.size(); ++k) {
    const TrackResult r = tracker.TrackFrame(ReadGrayImage(test_->ImagePath(test_->frames[k])), &test_->info.camera);
    if (r.mode == TrackMode::kLost) continue;
    EXPECT_LE(Error(r.locate.map_from_frame, k), 30.0) << "frame " << k << " (" << TrackModeName(r.mode) << ")";
    if (r.mode != TrackMode::kTracked || r.window_share >= 1.0) continue;
    const Rigid2& truth = test_->frames[k].truth_map_from_frame;
    const cv::Rect& w = r.window;
    const Eigen::Vector2d window_centre(w.x + 0.5 * (w.width - 1), w.y + 0.5 * (w.height - 1));
    const double frame_x = (truth * c).x(), window_x = (truth * window_centre).x();
    // Centred left of the border, within a quarter of the frame's width: a centred window
    // sees mostly flagged features, one on the right twice as many that are evidence.
    if (frame_x >= border || frame_x < border - 0.25 * test_->info.camera.width) continue;
    ++over_border;
    right_of_centre += window_x > frame_x + 1.0;
  }
  std::cout << over_border << " frames just left of the border tracked on a window, " << right_of_centre
            << " of them right of their centre\n";
  ASSERT_GE(over_border, 2);
  EXPECT_GE(right_of_centre, over_border * 3 / 4);
}

TEST_F(Tracking, AFrameBlurredAlongTheMotionIsTrackedAfterDeblurringAlongThePrediction) {
  // Each frame blurred by a long streak along its true image motion since the previous frame
  // (what a camera moving during its exposure sees): the tracked search loses most of them to
  // the global fallback or to "lost"; deconvolved along the predicted motion, they are tracked,
  // and no pose is wrong.
  const double kBlurPx = 24.0;
  const CameraModel& cam = test_->info.camera;
  const Eigen::Vector2d c(0.5 * (cam.width - 1), 0.5 * (cam.height - 1));
  cv::theRNG().state = 5;
  LocateOptions lo = localizer_->options();
  lo.retry.deblur_px = kBlurPx;
  const Localizer localizer(*db_, lo);
  std::vector<cv::Mat> blurred;
  for (size_t k = 0; k < test_->frames.size(); ++k) {
    const cv::Mat image = ReadGrayImage(test_->ImagePath(test_->frames[k]));
    if (k == 0) {
      blurred.push_back(image);
      continue;
    }
    const Rigid2& a = test_->frames[k - 1].truth_map_from_frame;
    const Rigid2& b = test_->frames[k].truth_map_from_frame;
    const Eigen::Vector2d motion = a.Inverse() * (b * c) - c;
    cv::Mat out, noise(image.size(), CV_32F);
    cv::filter2D(image, out, CV_32F, LineBlurKernel(motion.normalized(), kBlurPx), cv::Point(-1, -1), 0,
                 cv::BORDER_REFLECT);
    cv::randn(noise, 0.0, 6.0);
    cv::Mat(out + noise).convertTo(out, CV_8U);
    blurred.push_back(out);
  }
  auto run = [&](bool deblur, int* tracked, int* deblurred) {
    TrackOptions o;
    o.max_coast_frames = 40;  // keep predicting through lost frames
    o.deblur_along_motion = deblur;
    Tracker tracker(localizer, o);
    *tracked = *deblurred = 0;
    for (size_t k = 0; k < blurred.size(); ++k) {
      // The first two frames sharp, so the track has a velocity.
      const TrackResult r = tracker.TrackFrame(k < 2 ? ReadGrayImage(test_->ImagePath(test_->frames[k])) : blurred[k],
                                               &cam);
      if (r.mode == TrackMode::kLost) continue;
      EXPECT_LE(Error(r.locate.map_from_frame, k), 30.0) << "frame " << k << " (" << TrackModeName(r.mode) << ", " << r.locate.inliers << " inliers)";
      if (r.mode != TrackMode::kTracked || k < 2) continue;
      ++*tracked;
      *deblurred += r.locate.deblur_deg >= 0;
    }
  };
  int plain = 0, plain_deblurred = 0, with = 0, with_deblurred = 0;
  run(false, &plain, &plain_deblurred);
  run(true, &with, &with_deblurred);
  std::cout << "blurred along the motion: " << plain << " tracked without deblurring, " << with << " with ("
            << with_deblurred << " deblurred) of " << blurred.size() - 2 << "\n";
  EXPECT_EQ(plain_deblurred, 0);
  EXPECT_GT(with_deblurred, 0);
  EXPECT_GE(with, plain + 5);
}

TEST_F(Tracking, TheTrackStageWritesLocatesColumnsAndTheMode) {
  LocateStageOptions o;
  o.db = D("work/map.mgpsdb");
  o.capture = D("test");
  o.out = D("track.csv");
  o.track = true;
  const LocateStageSummary s = RunLocateStage(o);
  EXPECT_EQ(s.queries, features_.size());
  EXPECT_TRUE(s.has_truth);
  EXPECT_EQ(s.wrong_localized, 0u);
  EXPECT_EQ(s.correct, s.localized);
  EXPECT_GE(s.tracked, s.queries / 2);
  const CsvTable t = CsvTable::Read(o.out, "image");
  t.Require({"image", "localized", "x_px", "y_px", "theta", "reason", "correct", "mode"}, "track results");
  size_t tracked = 0;
  for (const CsvRow& row : t.rows()) {
    const std::string& mode = row.Text("mode");
    EXPECT_TRUE(mode == "tracked" || mode == "global" || mode == "lost") << mode;
    EXPECT_EQ(row.Text("localized") == "1", mode != "lost");
    tracked += mode == "tracked";
  }
  EXPECT_EQ(tracked, s.tracked);
  // A single image is no sequence.
  o.capture.clear();
  o.image = test_->ImagePath(test_->frames[0]);
  EXPECT_FALSE(o.Check());
}

}  // namespace
}  // namespace mgps
