#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/binary_io.h"
#include "core/matching.h"
#include "datasets/capture.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// Small frames keep the suite fast; the geometry is the paper's (0.16 mm per pixel).
// The generator's default texture and seed.
SynthOptions SmallOptions() {
  const SynthOptions defaults;
  return ::mgps::testing::SceneOptions(defaults.texture, 480, 384, 0.25, 0.2, defaults.seed);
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

TEST(Synth, ASmoothPatchLowersTheGroundContrastAndOnlyThere) {
  SynthOptions o;
  o.texture = "asphalt";
  o.area_width_m = o.area_height_m = 0.2;
  SynthOptions patched = o;
  patched.faults.smooth_patch_mm = 400;  // centred in the middle half: covers the area's middle
  patched.faults.smooth_contrast = 0.05;
  const SynthGround plain(o, false), smooth(patched, false);
  auto spread = [](const SynthGround& g, double cx, double cy) {
    double sum = 0, sum2 = 0;
    const int n = 60;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        bool occluded = false;
        const double a = g.Albedo(cx - 30 + i, cy - 30 + j, &occluded);
        sum += a, sum2 += a * a;
      }
    const double mean = sum / (n * n);
    return std::sqrt(std::max(0.0, sum2 / (n * n) - mean * mean));
  };
  const double inside_plain = spread(plain, 100, 100), inside_smooth = spread(smooth, 100, 100);
  EXPECT_LT(inside_smooth, 0.1 * inside_plain);
  EXPECT_GT(inside_smooth, 0.0);
  // Far outside the disc the ground is untouched.
  EXPECT_DOUBLE_EQ(spread(smooth, 2000, 2000), spread(plain, 2000, 2000));
}

TEST(Synth, SweepFaultsAreForDatabaseSessions) {
  SynthOptions o;
  o.session = "test";
  o.faults.gaps = 1;
  EXPECT_FALSE(o.Check());
  o.session = "database";
  EXPECT_TRUE(o.Check());
  o.faults.gap_frames = 0;
  EXPECT_FALSE(o.Check());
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
  const fs::path dir = ::mgps::testing::FreshTempPath("synth_capture");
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
  const FeatureStageSummary first = RunFeatureStage(::mgps::testing::InFolders(fo, read.dir, work.string()));
  EXPECT_EQ(first.extracted, read.frames.size());
  EXPECT_GT(first.keypoints, 100 * read.frames.size());
  const FeatureStageSummary second = RunFeatureStage(::mgps::testing::InFolders(fo, read.dir, work.string()));
  EXPECT_EQ(second.extracted, 0u);
  EXPECT_EQ(second.skipped, read.frames.size());
  fo.sift.contrast_threshold = 0.05;  // other settings: everything is redone
  EXPECT_EQ(RunFeatureStage(::mgps::testing::InFolders(fo, read.dir, work.string())).extracted, read.frames.size());
  fs::remove_all(dir);
}


// --- A hard day -------------------------------------------------------------------------------

// A hard-day test session: small frames, every condition on.
SynthOptions HardDayOptionsForTest(int frames) {
  SynthOptions o = SmallOptions();
  o.width = 160;
  o.height = 128;
  o.area_width_m = 0.3;
  o.area_height_m = 0.3;
  o.session = "test";
  o.test.frames = frames;
  o.test.hard.EnableAll();
  return o;
}

std::string FileBytes(const fs::path& path) { return ReadFileBytes(path.string()); }

fs::path TempDir(const std::string& name) {
  return ::mgps::testing::FreshTempPath("synth_" + name);
}

TEST(SynthHardDay, PresetRecordsEveryConditionAtTheRequestedRates) {
  const fs::path dir = TempDir("hard_rates");
  SynthOptions o = HardDayOptionsForTest(60);
  o.test.occluded_fraction = 0;  // no leaves on the ground: `occluded` is the occluders alone
  const HardDayOptions& h = o.test.hard;
  GenerateCapture(o, dir.string());
  // Every condition column is in the header, after `occluded`.
  std::ifstream in(dir / "frames.csv");
  std::string header;
  std::getline(in, header);
  std::string expected = "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded";
  for (const ConditionColumn& c : ConditionColumns()) expected += std::string(",") + c.name;
  EXPECT_EQ(header, expected);
  for (const char* name : {"tilt_deg", "light", "sun", "shadow", "gain", "gamma", "noise_sigma",
                           "motion_blur_px", "defocus_px", "jpeg_quality", "occluder_fraction"})
    EXPECT_NE(header.find(name), std::string::npos) << name;

  const Capture c = ReadCapture(dir.string());
  ASSERT_EQ(c.frames.size(), 60u);
  int shadow = 0, blur = 0, defocus = 0, jpeg = 0, occluders = 0;
  double min_scale = 10, max_scale = 0;
  // A condition's value within its range; a condition of some frames only (0 = absent) is
  // also counted.
  auto expect_in = [](double value, double lo, double hi, const char* what) {
    EXPECT_GE(value, lo) << what;
    EXPECT_LE(value, hi) << what;
  };
  auto count_in = [&](double value, double lo, double hi, int* count, const char* what) {
    if (!(value > 0)) return;
    ++*count;
    expect_in(value, lo, hi, what);
  };
  for (const FrameRecord& f : c.frames) {
    const FrameConditions& k = f.conditions;
    ASSERT_TRUE(k.Any());
    EXPECT_LE(k.tilt_deg, h.tilt_mount_deg + h.tilt_rock_deg + 1e-9);
    expect_in(k.light, h.cart_light_min, h.cart_light_max, "light");
    expect_in(k.sun, h.sun_min, h.sun_max, "sun");
    expect_in(k.gain, h.frame_gain_min, h.frame_gain_max, "gain");
    expect_in(k.gamma, h.frame_gamma_min, h.frame_gamma_max, "gamma");
    expect_in(k.noise_sigma, h.frame_noise_min, h.frame_noise_max, "noise");
    count_in(k.shadow, h.shadow_min, h.shadow_max, &shadow, "shadow");
    count_in(k.motion_blur_px, h.frame_motion_blur_min_px, h.frame_motion_blur_max_px, &blur, "motion blur");
    count_in(k.defocus_px, h.frame_defocus_min_px, h.frame_defocus_max_px, &defocus, "defocus");
    count_in(k.jpeg_quality, h.jpeg_quality_min, h.jpeg_quality_max, &jpeg, "jpeg");
    // Drawn until they cover at least the smallest fraction; one shape may overshoot.
    count_in(k.occluder_fraction, h.occluder_min, h.occluder_max + 0.15, &occluders, "occluders");
    // With no leaves on the ground, the covered fraction is exactly the occluders'.
    EXPECT_NEAR(f.occluded, k.occluder_fraction, 1e-9) << f.file;
    min_scale = std::min(min_scale, f.truth_scale);
    max_scale = std::max(max_scale, f.truth_scale);
  }
  const double n = c.frames.size();
  EXPECT_NEAR(shadow / n, h.shadow_probability, 0.15);
  EXPECT_NEAR(blur / n, h.frame_motion_blur_probability, 0.2);
  EXPECT_NEAR(defocus / n, h.frame_defocus_probability, 0.15);
  EXPECT_NEAR(jpeg / n, h.jpeg_probability, 0.2);
  EXPECT_NEAR(occluders / n, h.occluder_probability, 0.2);
  // Heights per run within 1 +- 4% (and a few jitter std), and different between runs.
  EXPECT_GT(min_scale, 1 - h.run_height_range - 4 * h.frame_height_jitter_max);
  EXPECT_LT(max_scale, 1 + h.run_height_range + 4 * h.frame_height_jitter_max);
  EXPECT_GT(max_scale - min_scale, 0.02);
  fs::remove_all(dir);
}

TEST(SynthHardDay, RunsShareOneHeightAndConditionsDrawIndependently) {
  SynthOptions all = HardDayOptionsForTest(40);
  const std::vector<PlannedFrame> a = PlanSession(all);
  SynthOptions one = all;
  one.test.hard = HardDayOptions();
  one.test.hard.shadows = true;
  const std::vector<PlannedFrame> b = PlanSession(one);
  ASSERT_EQ(a.size(), b.size());
  const Eigen::Vector2d centre(79.5, 63.5);
  for (size_t i = 0; i < a.size(); ++i) {
    // The path does not change with the conditions, and one condition's draws do not depend
    // on which others are on.
    EXPECT_NEAR((a[i].map_from_frame * centre - b[i].map_from_frame * centre).norm(), 0, 1e-9);
    EXPECT_EQ(a[i].hard.shadow, b[i].hard.shadow);
    EXPECT_EQ(b[i].hard.tilt, 0.0);
    EXPECT_EQ(b[i].hard.motion_blur_px, 0.0);
  }
  // Consecutive frames of one straight run share the run's height up to the per-frame jitter.
  int close = 0;
  for (size_t i = 1; i < a.size(); ++i)
    close += std::abs(a[i].map_from_frame.scale - a[i - 1].map_from_frame.scale) < 0.03;
  EXPECT_GT(close, static_cast<int>(a.size()) / 2);
}

// A tilted camera sees the ground in perspective: the image centre shows the truth centre, and
// an off-centre ground point appears where the ray cast puts it, not where the similarity would.
TEST(SynthHardDay, TiltedFrameCentreLandsOnTheTruth) {
  const fs::path dir = TempDir("tilt");
  fs::create_directories(dir);
  // A photo ground: mid gray with two bright Gaussian spots, 0.16 mm per photo pixel.
  const int side = 1000;
  const Eigen::Vector2d spot_a(500.3, 480.6), spot_b(690.2, 610.4);  // photo px (centres)
  cv::Mat photo(side, side, CV_16U);
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      double v = 0.3;
      for (const Eigen::Vector2d& s : {spot_a, spot_b}) {
        const double d2 = (x - s.x()) * (x - s.x()) + (y - s.y()) * (y - s.y());
        v += 0.35 * std::exp(-d2 / (2 * 2.5 * 2.5));  // below clipping after the exposure gain
      }
      photo.at<uint16_t>(y, x) = static_cast<uint16_t>(std::lround(v * 65535));
    }
  const std::string photo_path = (dir / "spots.png").string();
  ASSERT_TRUE(cv::imwrite(photo_path, photo));
  SynthOptions o;
  o.photo = photo_path;
  o.photo_mm_per_px = 0.16;
  o.width = 640;
  o.height = 480;
  o.area_width_m = o.area_height_m = 0.16;
  o.session = "test";
  o.test.frames = 1;
  o.test.exposure = 1.0;
  o.test.gamma = 1.0;
  o.test.wear = false;
  o.test.occluded_fraction = 0;
  o.test.hard.tilt = true;
  o.effects.distortion = o.effects.vignetting = o.effects.exposure = false;
  o.effects.noise = o.effects.motion_blur = o.effects.defocus = false;
  const CameraModel camera = SynthCamera(o);
  const SynthGround ground(o, true);
  const Eigen::Vector2d centre(camera.cx, camera.cy);
  // The photo pixel centre (i + 0.5) * 0.16 mm is the spot's ground position.
  const Eigen::Vector2d a_mm = (spot_a + Eigen::Vector2d(0.5, 0.5)) * 0.16;
  const Eigen::Vector2d b_mm = (spot_b + Eigen::Vector2d(0.5, 0.5)) * 0.16;
  for (const double dir_deg : {30.0, 330.0}) {  // directions where perspective shows at spot b
    PlannedFrame f = PlanSession(o)[0];
    f.has_hard_day = true;
    f.hard = HardDayFrame();
    f.hard.tilt = 4.0 * M_PI / 180;
    f.hard.tilt_dir = dir_deg * M_PI / 180;
    f.map_from_frame = Sim2(1.0, 0.3, Eigen::Vector2d::Zero());
    f.map_from_frame.t = a_mm / o.mm_per_px - f.map_from_frame * centre;
    // The centre ray meets the ground at the truth centre.
    EXPECT_NEAR((GroundOfPixel(o, camera, f, centre) - a_mm).norm(), 0, 1e-9);
    const cv::Mat image = RenderFrame(ground, camera, o, true, f, 1);
    auto centroid = [&](const Eigen::Vector2d& guess) {
      double sw = 0, sx = 0, sy = 0;
      const double background = image.at<uchar>(10, 10);
      for (int y = static_cast<int>(guess.y()) - 14; y <= static_cast<int>(guess.y()) + 14; ++y)
        for (int x = static_cast<int>(guess.x()) - 14; x <= static_cast<int>(guess.x()) + 14; ++x) {
          const double w = std::max(0.0, image.at<uchar>(y, x) - background - 3.0);
          sw += w;
          sx += w * x;
          sy += w * y;
        }
      return Eigen::Vector2d(sx / sw, sy / sw);
    };
    EXPECT_LT((centroid(centre) - centre).norm(), 0.3) << "tilt towards " << dir_deg;
    // Where spot b appears: the perspective projection of its ground point (an independent
    // forward projection: ground -> level camera -> tilted camera -> pixel).
    const Eigen::Vector3d axis(-std::sin(f.hard.tilt_dir), std::cos(f.hard.tilt_dir), 0);
    const Eigen::Matrix3d tilt = Eigen::AngleAxisd(f.hard.tilt, axis).toRotationMatrix();
    const double height = o.camera_height_mm;
    // Where the centre ray meets the ground, from the point below the camera (level axes).
    const Eigen::Vector3d centre_ray = tilt * Eigen::Vector3d(0, 0, 1);
    const Eigen::Vector2d centre_hit = height * centre_ray.head<2>() / centre_ray.z();
    const Eigen::Matrix2d heading = Rigid2(0.3, 0, 0).R();
    const Eigen::Vector2d rel = heading.transpose() * (b_mm - a_mm) + centre_hit;
    const Eigen::Vector3d cam = tilt.transpose() * Eigen::Vector3d(rel.x(), rel.y(), height);
    const Eigen::Vector2d expected = centre + camera.fx * cam.head<2>() / cam.z();
    const Eigen::Vector2d similarity = f.map_from_frame.Inverse() * (b_mm / o.mm_per_px);
    const Eigen::Vector2d seen = centroid(expected);
    EXPECT_LT((seen - expected).norm(), 0.3) << "tilt towards " << dir_deg;
    EXPECT_GT((similarity - expected).norm(), 1.5) << "a rotation-only tilt would not show this";
    EXPECT_NEAR((GroundOfPixel(o, camera, f, expected) - b_mm).norm(), 0, 1e-6);
  }
  fs::remove_all(dir);
}

TEST(SynthHardDay, CapturesAreTheSameWhateverTheThreadCount) {
  const fs::path one = TempDir("threads1"), two = TempDir("threads3");
  SynthOptions o = HardDayOptionsForTest(10);
  o.threads = 1;
  const Capture a = GenerateCapture(o, one.string());
  o.threads = 3;
  const Capture b = GenerateCapture(o, two.string());
  ASSERT_EQ(a.frames.size(), b.frames.size());
  EXPECT_EQ(FileBytes(one / "frames.csv"), FileBytes(two / "frames.csv"));
  for (const FrameRecord& f : a.frames) EXPECT_EQ(FileBytes(one / f.file), FileBytes(two / f.file)) << f.file;
  // And the conditions change the images.
  int changed = 0;
  SynthOptions plain = o;
  plain.test.hard = HardDayOptions();
  const fs::path three = TempDir("plain");
  GenerateCapture(plain, three.string());
  for (const FrameRecord& f : a.frames) changed += FileBytes(one / f.file) != FileBytes(three / f.file);
  EXPECT_EQ(changed, static_cast<int>(a.frames.size()));
  fs::remove_all(one);
  fs::remove_all(two);
  fs::remove_all(three);
}

TEST(SynthHardDay, SwitchedOffItChangesNothing) {
  const fs::path plain = TempDir("default"), off = TempDir("off");
  SynthOptions o = HardDayOptionsForTest(6);
  o.test.hard = HardDayOptions();
  const Capture a = GenerateCapture(o, plain.string());
  // Every condition explicitly off, with other ranges: the same capture, byte for byte.
  HardDayOptions& h = o.test.hard;
  h.run_height_range = 0.2;
  h.tilt_mount_deg = 5;
  h.shadow_probability = 1;
  h.frame_motion_blur_probability = 1;
  h.jpeg_probability = 1;
  h.occluder_probability = 1;
  ASSERT_FALSE(h.Any());
  GenerateCapture(o, off.string());
  EXPECT_EQ(FileBytes(plain / "frames.csv"), FileBytes(off / "frames.csv"));
  for (const FrameRecord& f : a.frames) EXPECT_EQ(FileBytes(plain / f.file), FileBytes(off / f.file)) << f.file;
  // ... and frames.csv keeps its 8 columns.
  std::ifstream in(plain / "frames.csv");
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded");
  for (const FrameRecord& f : ReadCapture(plain.string()).frames) EXPECT_FALSE(f.conditions.Any());
  // A database session ignores the hard day.
  SynthOptions db = SmallOptions();
  db.width = 160;
  db.height = 128;
  db.area_width_m = db.area_height_m = 0.1;
  const fs::path db_plain = TempDir("db_plain"), db_hard = TempDir("db_hard");
  GenerateCapture(db, db_plain.string());
  db.test.hard.EnableAll();
  GenerateCapture(db, db_hard.string());
  EXPECT_EQ(FileBytes(db_plain / "frames.csv"), FileBytes(db_hard / "frames.csv"));
  EXPECT_EQ(FileBytes(db_plain / "frames/frame000001.png"), FileBytes(db_hard / "frames/frame000001.png"));
  for (const fs::path& d : {plain, off, db_plain, db_hard}) fs::remove_all(d);
}

}  // namespace
}  // namespace mgps
