#include <cmath>
#include <filesystem>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/matching.h"
#include "datasets/capture.h"
#include "datasets/feature_stage.h"
#include "datasets/synth.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// Small frames keep the suite fast; the geometry is the paper's (0.16 mm per pixel).
SynthOptions SmallOptions() {
  SynthOptions o;
  o.width = 480;
  o.height = 384;
  o.area_width_m = 0.25;
  o.area_height_m = 0.2;
  o.threads = 2;
  return o;
}

// Relative pose b_from_a of two planned frames (ideal pixels of a into ideal pixels of b).
Rigid2 TruthBFromA(const PlannedFrame& a, const PlannedFrame& b) {
  return (b.map_from_frame.Inverse() * a.map_from_frame).ToRigid();
}

FeatureSet Features(const cv::Mat& image, const CameraModel& camera) {
  FeatureSet f = ExtractSift(image, SiftOptions());
  for (Keypoint& k : f.keypoints) {
    const Eigen::Vector2d p = camera.Undistort(Eigen::Vector2d(k.x, k.y));
    k.x = static_cast<float>(p.x());
    k.y = static_cast<float>(p.y());
  }
  return f;
}

TEST(Synth, PlanIsDeterministicAndCoversTheArea) {
  SynthOptions o = SmallOptions();
  const std::vector<PlannedFrame> a = PlanSession(o), b = PlanSession(o);
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GE(a.size(), 4u);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].map_from_frame.t, b[i].map_from_frame.t);
    EXPECT_EQ(a[i].map_from_frame.theta, b[i].map_from_frame.theta);
  }
  // Return sweeps have the camera turned round.
  bool turned = false;
  for (const PlannedFrame& f : a) turned |= std::abs(std::abs(f.map_from_frame.theta) - M_PI) < 0.2;
  EXPECT_TRUE(turned);
  o.seed = 8;
  EXPECT_NE(PlanSession(o)[0].map_from_frame.t, a[0].map_from_frame.t);
  // The test session follows another path with free headings.
  o = SmallOptions();
  o.session = "test";
  o.test.frames = 12;
  const std::vector<PlannedFrame> t = PlanSession(o);
  EXPECT_EQ(t.size(), 12u);
}

TEST(Synth, RenderingIsDeterministicForASeed) {
  SynthOptions o = SmallOptions();
  const CameraModel camera = SynthCamera(o);
  const std::vector<PlannedFrame> plan = PlanSession(o);
  const SynthGround ground(o, false);
  const cv::Mat a = RenderFrame(ground, camera, o, false, plan[1], 42);
  const cv::Mat b = RenderFrame(ground, camera, o, false, plan[1], 42);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  const cv::Mat c = RenderFrame(ground, camera, o, false, plan[1], 43);  // other sensor noise
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1), 0.0);
  SynthOptions other = o;
  other.seed = 99;
  const cv::Mat d = RenderFrame(SynthGround(other, false), camera, o, false, plan[1], 42);
  EXPECT_GT(cv::norm(a, d, cv::NORM_L1) / a.total(), 5.0);  // other ground
}

// The generator's ground truth is right: two overlapping frames, rendered with every camera
// effect, matched with SIFT and RANSAC, give the truth relative pose to 0.5 px and 0.05 deg.
TEST(Synth, GroundTruthAgreesWithSiftRansac) {
  SynthOptions o = SmallOptions();
  o.height_jitter = 0;  // a rigid relation (scale jitter is covered by truth_scale)
  o.heading_jitter_deg = 3;
  const CameraModel camera = SynthCamera(o);
  ASSERT_TRUE(camera.HasDistortion());
  const std::vector<PlannedFrame> plan = PlanSession(o);
  const SynthGround ground(o, false);
  const int pairs[][2] = {{0, 1}, {1, 2}};
  for (const auto& pr : pairs) {
    const PlannedFrame& fa = plan[pr[0]];
    const PlannedFrame& fb = plan[pr[1]];
    const FeatureSet a = Features(RenderFrame(ground, camera, o, false, fa, 1), camera);
    const FeatureSet b = Features(RenderFrame(ground, camera, o, false, fb, 2), camera);
    RansacOptions ro;
    ro.threshold = 2.0;
    const PairFit fit = FitFramePair(a, b, MatchOptions(), ro);
    ASSERT_TRUE(fit.ransac.success);
    EXPECT_GE(fit.ransac.inliers.size(), 40u);
    const Rigid2 truth = TruthBFromA(fa, fb);
    // Compare where the frame centre of a lands in b.
    const Eigen::Vector2d centre(camera.cx, camera.cy);
    EXPECT_LT((fit.ransac.model * centre - truth * centre).norm(), 0.5)
        << "pair " << pr[0] << "-" << pr[1];
    EXPECT_LT(AngleDistance(fit.ransac.model.theta, truth.theta) * 180 / M_PI, 0.05);
  }
}

TEST(Synth, FarApartFramesDoNotMatch) {
  SynthOptions o = SmallOptions();
  o.area_width_m = 3.0;
  o.area_height_m = 0.2;
  const CameraModel camera = SynthCamera(o);
  const std::vector<PlannedFrame> plan = PlanSession(o);
  const SynthGround ground(o, false);
  const FeatureSet a = Features(RenderFrame(ground, camera, o, false, plan.front(), 1), camera);
  const FeatureSet b = Features(RenderFrame(ground, camera, o, false, plan.back(), 2), camera);
  ASSERT_GT(a.size(), 100u);
  ASSERT_GT(b.size(), 100u);
  RansacOptions ro;
  ro.min_inliers = 2;
  const PairFit fit = FitFramePair(a, b, MatchOptions(), ro);
  EXPECT_TRUE(!fit.ransac.success || fit.ransac.inliers.size() < 12u)
      << fit.ransac.inliers.size() << " inliers between frames 3 m apart";
}

TEST(Synth, TestDayHasLeavesAndOtherExposure) {
  SynthOptions o = SmallOptions();
  o.session = "test";
  o.test.frames = 6;
  o.test.occluded_fraction = 0.3;
  const CameraModel camera = SynthCamera(o);
  const std::vector<PlannedFrame> plan = PlanSession(o);
  const SynthGround ground(o, true);
  double total = 0;
  for (const PlannedFrame& f : plan) {
    double occluded = 0;
    RenderFrame(ground, camera, o, true, f, 3, &occluded);
    total += occluded;
  }
  EXPECT_GT(total / plan.size(), 0.1);
  EXPECT_LT(total / plan.size(), 0.6);
}

TEST(Synth, GenerateCaptureWritesAReadableCaptureWithTruth) {
  const fs::path dir = fs::temp_directory_path() / ("mgps_synth_capture_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  SynthOptions o = SmallOptions();
  const Capture written = GenerateCapture(o, dir.string());
  const Capture read = ReadCapture(dir.string());
  ASSERT_EQ(read.frames.size(), written.frames.size());
  EXPECT_TRUE(read.HasTruth());
  EXPECT_EQ(read.info.texture, "asphalt");
  EXPECT_EQ(read.info.truth_source, "synthetic");
  EXPECT_NEAR(read.frames[2].truth_map_from_frame.t.x(), written.frames[2].truth_map_from_frame.t.x(), 1e-6);
  // Features stage: every frame extracted once, then skipped as up to date.
  FeatureStageOptions fo;
  fo.threads = 2;
  const fs::path work = dir / "work";
  const FeatureStageSummary first = RunFeatureStage(read, work.string(), fo);
  EXPECT_EQ(first.extracted, read.frames.size());
  EXPECT_GT(first.keypoints, 100 * read.frames.size());
  const FeatureStageSummary second = RunFeatureStage(read, work.string(), fo);
  EXPECT_EQ(second.extracted, 0u);
  EXPECT_EQ(second.skipped, read.frames.size());
  fo.sift.contrast_threshold = 0.05;  // other settings: everything is redone
  EXPECT_EQ(RunFeatureStage(read, work.string(), fo).extracted, read.frames.size());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mgps
