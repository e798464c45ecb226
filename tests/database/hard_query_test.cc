// Queries from a camera whose height and tilt differ from the mapping day's, rendered over a
// small synthetic map: the scale-aware localizer finds them within 1 px at the frame centre
// and reports the frame scale.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/image_io.h"
#include "database/stages.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"
#include "core/pose_error.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

SynthOptions MapOptions() { return ::mgps::testing::SceneOptions("asphalt", 480, 384, 0.24, 0.2, 5); }

class HardQuery : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() / ("mgps_hard_query_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    GenerateCapture(MapOptions(), D("db"));
    FeatureStageOptions f;
    f.threads = 2;
    RunFeatureStage(::mgps::testing::InFolders(f, D("db"), D("work")));
    BuildDbStageOptions b;
    b.capture = D("db");
    b.work = D("work");
    b.poses = "truth";
    b.db.threads = 2;
    b.db.dims = 8;
    RunBuildDbStage(b);
    db_ = new MapDatabase(ReadMapDatabase(D("work/map.mgpsdb")));
  }
  static void TearDownTestSuite() {
    delete db_;
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string D(const std::string& name) { return (*dir_ / name).string(); }

  // The map's ground on a test day without wear or leaves (tilted frames with `tilt`).
  static SynthOptions TestDay(bool tilt = false) {
    SynthOptions o = MapOptions();
    o.session = "test";
    o.test.wear = false;
    o.test.occluded_fraction = 0;
    o.test.hard.tilt = tilt;
    return o;
  }

  // The frame of `camera` centred at centre_mm of the ground, turned by theta, at frame scale
  // `scale` (camera height over the map's).
  static PlannedFrame FrameAt(const SynthOptions& o, const CameraModel& camera, double scale, double theta,
                              const Eigen::Vector2d& centre_mm) {
    PlannedFrame f;
    f.map_from_frame = Sim2(scale, theta, Eigen::Vector2d::Zero());
    f.map_from_frame.t = centre_mm / o.mm_per_px - f.map_from_frame * Eigen::Vector2d(camera.cx, camera.cy);
    return f;
  }

  // The test-day frame (untilted) of FrameAt.
  static PlannedFrame TestFrameAt(double scale, double theta, const Eigen::Vector2d& centre_mm) {
    const SynthOptions o = TestDay();
    return FrameAt(o, SynthCamera(o), scale, theta, centre_mm);
  }

  // The test-day frame of TestFrameAt (scale 1) with a motion blur of blur_px px along
  // motion_in_map.
  static PlannedFrame BlurredFrameAt(double theta, const Eigen::Vector2d& centre_mm, double blur_px,
                                     const Eigen::Vector2d& motion_in_map) {
    PlannedFrame f = TestFrameAt(1.0, theta, centre_mm);
    f.has_hard_day = true;
    f.hard.motion_blur_px = blur_px;
    f.motion_in_map = motion_in_map;
    return f;
  }

  // Renders the test-day frame f to D(name) with noise seed `seed`; returns the path.
  static std::string WriteTestFrame(const std::string& name, const PlannedFrame& f, uint64_t seed) {
    const SynthOptions o = TestDay();
    const std::string path = D(name);
    WriteImage(path, RenderFrame(SynthGround(o, true), SynthCamera(o), o, true, f, seed));
    return path;
  }

  // Renders a test-day frame centred at centre_mm, turned by theta, at frame scale `scale`
  // (camera height over the map's), tilted by tilt_deg towards tilt_dir_deg, and localizes it.
  static void Check(double scale, double tilt_deg, double tilt_dir_deg, const Eigen::Vector2d& centre_mm,
                    double theta) {
    const SynthOptions o = TestDay(tilt_deg > 0);
    const CameraModel camera = SynthCamera(o);
    const SynthGround ground(o, true);
    PlannedFrame f = FrameAt(o, camera, scale, theta, centre_mm);
    f.has_hard_day = tilt_deg > 0;
    f.hard.tilt = tilt_deg * M_PI / 180.0;
    f.hard.tilt_dir = tilt_dir_deg * M_PI / 180.0;
    const std::string path = D("query.png");
    WriteImage(path, RenderFrame(ground, camera, o, true, f, 17));
    const Localizer localizer(*db_, LocateOptions());
    const LocateResult r = localizer.LocateImage(path, &camera);
    const std::string what = "scale " + std::to_string(scale) + ", tilt " + std::to_string(tilt_deg);
    ASSERT_TRUE(r.localized) << what << ": " << r.reason;
    const PoseError e = ComputePoseError(r.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height));
    const double error_px = e.px;
    EXPECT_LT(e.px, 1.0) << what;
    EXPECT_LT(e.deg, 0.2) << what;
    EXPECT_NEAR(r.scale, scale, 0.01) << what;
    if (tilt_deg > 0) {
      EXPECT_TRUE(r.perspective) << what;
    }
    std::cout << what << ": error " << error_px << " px, scale " << r.scale << ", inliers " << r.inliers << "\n";
  }

  static fs::path* dir_;
  static MapDatabase* db_;
};
fs::path* HardQuery::dir_ = nullptr;
MapDatabase* HardQuery::db_ = nullptr;

TEST_F(HardQuery, LowerCameraScale092) { Check(0.92, 0, 0, Eigen::Vector2d(110, 95), 0.8); }
TEST_F(HardQuery, HigherCameraScale108) { Check(1.08, 0, 0, Eigen::Vector2d(130, 105), -2.1); }
TEST_F(HardQuery, TiltedCamera25Deg) {
  Check(1.0, 2.5, 35, Eigen::Vector2d(120, 100), 1.3);
  Check(1.03, 2.5, 200, Eigen::Vector2d(100, 90), -0.4);
}

// The paper's rigid model (max_scale_change 0) loses a frame 8 % off the map's scale.
TEST_F(HardQuery, RigidModelDoesNotCoverScale) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  const PlannedFrame f = TestFrameAt(1.08, 0.5, Eigen::Vector2d(120, 100));
  const std::string path = WriteTestFrame("query_rigid.png", f, 19);
  LocateOptions rigid;
  rigid.vote.max_scale_change = 0;
  rigid.verify.max_perspective = 0;
  rigid.retry.deblur_px = 0;  // the model alone (a deconvolved retry is another frame)
  const LocateResult r = Localizer(*db_, rigid).LocateImage(path, &camera);
  const double error_px =
      r.localized ? ComputePoseError(r.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height)).px : 0.0;
  std::cout << "rigid model at scale 1.08: " << (r.localized ? "localized" : r.reason) << ", error " << error_px << " px\n";
  // Either not localized, or (if the centre features carry it) clearly less precise.
  EXPECT_TRUE(!r.localized || error_px > 0.3) << error_px;
}

// A frame with 24 px of motion blur (more than this small map's features survive): the frame
// as it is does not localize; the deblurring retry for that length does (within 1 px) and
// says which direction it removed. A frame that localizes as it is gets no retry.
TEST_F(HardQuery, MotionBlurredFrameLocalizes) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  PlannedFrame f = BlurredFrameAt(2.2, Eigen::Vector2d(115, 98), 24, Eigen::Vector2d(0.6, 0.8));
  const std::string path = WriteTestFrame("query_blur.png", f, 23);
  LocateOptions plain;
  plain.retry.deblur_px = 0;
  const LocateResult without = Localizer(*db_, plain).LocateImage(path, &camera);
  LocateOptions retry;
  retry.retry.deblur_px = 24;
  const LocateResult with = Localizer(*db_, retry).LocateImage(path, &camera);
  std::cout << "24 px motion blur: as it is " << (without.localized ? "localized" : without.reason) << " ("
            << without.inliers << " inliers); with retries " << (with.localized ? "localized" : with.reason) << " ("
            << with.inliers << " inliers, deblurred along " << with.deblur_deg << " deg)\n";
  ASSERT_TRUE(with.localized) << with.reason;
  EXPECT_LT(ComputePoseError(with.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height)).px, 1.0);
  EXPECT_FALSE(without.localized);
  EXPECT_GE(with.deblur_deg, 0);
  EXPECT_LT(with.deblur_deg, 180);
  // The heat map shows the votes of the attempt that found the pose: its peak at the truth.
  VoteMap votes;
  const LocateResult again = Localizer(*db_, retry).LocateImage(path, &camera, &votes);
  ASSERT_TRUE(again.localized);
  const Eigen::Vector2d truth_centre = f.map_from_frame * Eigen::Vector2d(camera.cx, camera.cy);
  EXPECT_LT((votes.peak - truth_centre).norm(), 2 * LocateOptions().vote.cell_px);
  // The same frame, sharp: localized as it is, no retry.
  f.hard.motion_blur_px = 0;
  WriteTestFrame("query_blur.png", f, 23);
  const LocateResult sharp = Localizer(*db_, retry).LocateImage(path, &camera);
  ASSERT_TRUE(sharp.localized) << sharp.reason;
  EXPECT_LT(sharp.deblur_deg, 0);
}

// A frame whose longest blur an 8 px deconvolution does not undo: 8 px along the four
// directions alone leaves it unlocalized; the second round, for a longer blur along the same
// directions, localizes it within 1 px.
TEST_F(HardQuery, ALongBlurIsUndoneByTheSecondRound) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  const PlannedFrame f = BlurredFrameAt(-0.7, Eigen::Vector2d(120, 100), 24, Eigen::Vector2d(1.0, 0.0));
  const std::string path = WriteTestFrame("query_long_blur.png", f, 29);
  LocateOptions short_only;
  short_only.retry.deblur_px = 8;
  short_only.retry.deblur_long_px = 0;
  short_only.retry.soft_nsr = 0;  // the second round alone
  const LocateResult without = Localizer(*db_, short_only).LocateImage(path, &camera);
  LocateOptions both = short_only;
  both.retry.deblur_long_px = 24;
  const LocateResult with = Localizer(*db_, both).LocateImage(path, &camera);
  std::cout << "24 px blur: 8 px rounds " << (without.localized ? "localized" : without.reason) << ", with the "
            << "24 px round " << (with.localized ? "localized" : with.reason) << " (" << with.inliers << " inliers)\n";
  EXPECT_FALSE(without.localized);
  ASSERT_TRUE(with.localized) << with.reason;
  EXPECT_LT(ComputePoseError(with.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height)).px, 1.0);
  EXPECT_GE(with.deblur_deg, 0);
}

// The rounds LocateFrame tries, in order: deblur_px then deblur_long_px at deblur_nsr, then the
// same lengths at soft_nsr along soft_directions; none without deblur_px, no soft round at the
// same ratio.
TEST(DeblurRounds, OrderAndSwitches) {
  LocateRetryOptions o;
  o.deblur_px = 8;
  o.deblur_long_px = 11;
  o.deblur_nsr = 0.05;
  o.deblur_directions = 4;
  o.soft_nsr = 0;
  EXPECT_EQ(DeblurRounds(o).size(), 2u);
  o.soft_nsr = 0.15;
  o.soft_directions = 8;
  const std::vector<DeblurRound> rounds = DeblurRounds(o);
  ASSERT_EQ(rounds.size(), 4u);
  const double want[4][3] = {{8, 0.05, 4}, {11, 0.05, 4}, {8, 0.15, 8}, {11, 0.15, 8}};
  for (size_t k = 0; k < 4; ++k) {
    EXPECT_EQ(rounds[k].length_px, want[k][0]) << k;
    EXPECT_EQ(rounds[k].nsr, want[k][1]) << k;
    EXPECT_EQ(rounds[k].directions, want[k][2]) << k;
  }
  o.deblur_long_px = 0;
  EXPECT_EQ(DeblurRounds(o).size(), 2u);
  o.soft_nsr = o.deblur_nsr;
  EXPECT_EQ(DeblurRounds(o).size(), 1u);
  o.deblur_px = 0;
  EXPECT_TRUE(DeblurRounds(o).empty());
}

// The 24 px motion blur of MotionBlurredFrameLocalizes, with rounds whose noise-to-signal ratio
// (9) smooths the deconvolution into a blur of its own: the frame stays unlocalized, and the
// soft round at 0.05 localizes it within 1 px.
TEST_F(HardQuery, TheSoftRoundTriesAnotherNoiseToSignalRatio) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  const PlannedFrame f = BlurredFrameAt(2.2, Eigen::Vector2d(115, 98), 24, Eigen::Vector2d(0.6, 0.8));
  const std::string path = WriteTestFrame("query_soft.png", f, 23);
  LocateOptions hard;
  hard.retry.deblur_px = 24;
  hard.retry.deblur_long_px = 0;
  hard.retry.deblur_nsr = 9;
  hard.retry.soft_nsr = 0;
  const LocateResult without = Localizer(*db_, hard).LocateImage(path, &camera);
  LocateOptions soft = hard;
  soft.retry.soft_nsr = 0.05;
  soft.retry.soft_directions = 4;
  const LocateResult with = Localizer(*db_, soft).LocateImage(path, &camera);
  std::cout << "24 px blur at nsr 9: " << (without.localized ? "localized" : without.reason) << "; with the soft round "
            << (with.localized ? "localized" : with.reason) << " (" << with.inliers << " inliers)\n";
  EXPECT_FALSE(without.localized);
  ASSERT_TRUE(with.localized) << with.reason;
  EXPECT_LT(ComputePoseError(with.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height)).px, 1.0);
  EXPECT_GE(with.deblur_deg, 0);
}

// A map whose SIFT keeps only the 5 strongest keypoints (sift.max_features; fewer than the
// verdict's 6 inliers): a query that fails with as few is tried again with retry.max_features,
// as it is (no deconvolution), filled to that many at a lower contrast threshold, and localizes;
// with the retry off it stays unlocalized.
TEST_F(HardQuery, AFrameUnderAKeypointCapIsRetriedWithMore) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  const PlannedFrame f = TestFrameAt(1.0, 1.1, Eigen::Vector2d(118, 97));
  const std::string path = WriteTestFrame("query_capped.png", f, 37);
  LocateOptions capped;
  capped.sift.max_features = 5;
  capped.retry.deblur_px = 0;
  // The frame located with the map's cap of 5 and retries of up to `retry` keypoints.
  auto locate = [&](int retry) {
    LocateOptions lo = capped;
    lo.retry.max_features = retry;
    return Localizer(*db_, lo).LocateImage(path, &camera);
  };
  const LocateResult without = locate(0), with = locate(2000);
  std::cout << "5 keypoints: " << (without.localized ? "localized" : without.reason) << "; retried with up to 2000: "
            << (with.localized ? "localized" : with.reason) << " (" << with.features << " features, "
            << with.inliers << " inliers)\n";
  EXPECT_FALSE(without.localized);
  EXPECT_LE(without.features, 5);
  ASSERT_TRUE(with.localized) << with.reason;
  // Filled beyond what the contrast threshold finds, at a lower one (the frame has fewer).
  SiftOptions uncapped = capped.QuerySift();
  uncapped.max_features = 0;
  const size_t at_threshold = ExtractSift(ReadGrayImage(path), uncapped).size();
  ASSERT_LT(at_threshold, 2000u);
  EXPECT_GT(with.features, static_cast<int>(at_threshold));
  EXPECT_LE(with.features, 2000);
  EXPECT_LT(with.deblur_deg, 0);
  EXPECT_LT(ComputePoseError(with.map_from_frame, f.map_from_frame, FrameCentre(o.width, o.height)).px, 1.0);
  // At most the cap: no retry.
  EXPECT_FALSE(locate(5).localized);
}

// Queries keep more keypoints than map images on faint ground (the adaptive rule fills a query
// further and lower), and exactly a map image's keypoints on ground above the rule's trigger.
TEST_F(HardQuery, AFaintQueryKeepsMoreKeypointsThanAMapImage) {
  const SynthOptions o = TestDay();
  const CameraModel camera = SynthCamera(o);
  const SynthGround ground(o, true);
  const PlannedFrame f = FrameAt(o, camera, 1.0, 0.4, Eigen::Vector2d(110, 100));
  const cv::Mat rich = RenderFrame(ground, camera, o, true, f, 31);
  cv::Mat faint;
  rich.convertTo(faint, CV_8U, 0.15, 128.0 * 0.85);
  const LocateOptions lo;
  const SiftOptions query = lo.QuerySift();
  EXPECT_EQ(query.adaptive_fill, std::max(lo.sift.adaptive_fill, lo.query_adaptive_fill));
  EXPECT_EQ(query.min_contrast_threshold, std::min(lo.sift.min_contrast_threshold, lo.query_min_contrast_threshold));
  const FeatureSet map_faint = ExtractSift(faint, lo.sift), query_faint = ExtractSift(faint, query);
  std::cout << "faint frame: " << map_faint.size() << " keypoints as a map image, " << query_faint.size()
            << " as a query\n";
  ASSERT_GE(map_faint.size(), 20u);
  EXPECT_GT(query_faint.size(), map_faint.size() * 3 / 2);
  EXPECT_LE(query_faint.size(), static_cast<size_t>(std::ceil(query.min_features_per_mpx * query.adaptive_fill *
                                                             faint.cols * faint.rows * 1e-6)));
  size_t found = 0;
  for (const Keypoint& a : map_faint.keypoints)
    for (const Keypoint& b : query_faint.keypoints)
      if (std::abs(a.x - b.x) < 1e-3 && std::abs(a.y - b.y) < 1e-3) {
        ++found;
        break;
      }
  EXPECT_GE(found, map_faint.size() * 9 / 10);
  // Rich ground: the same keypoints either way.
  const FeatureSet map_rich = ExtractSift(rich, lo.sift), query_rich = ExtractSift(rich, query);
  ASSERT_GE(map_rich.size(), static_cast<size_t>(lo.sift.min_features_per_mpx * rich.cols * rich.rows * 1e-6));
  EXPECT_EQ(map_rich.size(), query_rich.size());
  // 0 = the map's values.
  LocateOptions off;
  off.query_adaptive_fill = 0;
  off.query_min_contrast_threshold = 0;
  EXPECT_TRUE(SameSiftSettings(off.QuerySift(), off.sift));
}

}  // namespace
}  // namespace mgps
