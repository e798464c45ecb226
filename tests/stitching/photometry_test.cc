// The mosaic's photometric compensation: the flat field and per-frame gains estimated from a
// synthetic capture whose vignetting and exposure drift are known.
#include <unistd.h>

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

#include "simulation/synth.h"
#include "stitching/mosaic.h"
#include "stitching/photometry.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

struct Scene {
  Capture capture;
  std::vector<MosaicFrame> frames;
};

Scene MakeScene(const std::string& name, bool effects) {
  SynthOptions o = ::mgps::testing::SceneOptions("concrete", 320, 256, 0.2, 0.2, 5);
  o.effects.vignetting = effects;
  o.effects.exposure = effects;
  if (effects) o.effects.exposure_jitter = 0.08;
  const fs::path dir = ::mgps::testing::FreshTempPath("photometry_" + name);
  Scene s;
  s.capture = GenerateCapture(o, dir.string());
  for (const FrameRecord& f : s.capture.frames)
    s.frames.push_back({f.index, s.capture.ImagePath(f), Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t)});
  return s;
}

// The generator's vignetting at observed pixel (x, y), relative to the centre.
double ModelVignetting(const CameraModel& c, double strength, double x, double y) {
  const double half_diag2 = 0.25 * (double(c.width) * c.width + double(c.height) * c.height);
  const double r2 = ((x - c.cx) * (x - c.cx) + (y - c.cy) * (y - c.cy)) / half_diag2;
  return 1.0 - strength * (0.7 * r2 + 0.3 * r2 * r2);
}

TEST(Photometry, FindsTheVignettingAndEvensTheOverlaps) {
  const Scene s = MakeScene("on", true);
  ASSERT_GE(s.frames.size(), 15u);
  PhotometryOptions o;
  o.threads = 2;
  const Photometry p = EstimatePhotometry(s.capture.info.camera, s.frames, o);
  const CameraModel& c = s.capture.info.camera;
  const double strength = SynthOptions().effects.vignetting_strength;
  ASSERT_FALSE(p.flat.empty());
  const double centre = p.flat.at<float>(static_cast<int>(c.cy), static_cast<int>(c.cx));
  // Corners, edge midpoints and a point between: within 4 % of the generator's falloff.
  for (const auto& [x, y] : std::vector<std::pair<int, int>>{{0, 0}, {c.width - 1, c.height - 1}, {0, c.height / 2},
                                                             {c.width / 2, 0}, {c.width / 4, c.height / 4}}) {
    EXPECT_NEAR(p.flat.at<float>(y, x) / centre, ModelVignetting(c, strength, x, y), 0.04) << x << "," << y;
  }
  EXPECT_NEAR(p.corner_ratio, 1.0 - strength, 0.04);
  ASSERT_EQ(p.gain.size(), s.frames.size());
  EXPECT_GT(p.pairs, s.frames.size());
  EXPECT_LT(p.overlap_rms_after, 0.6 * p.overlap_rms_before) << p.overlap_rms_before << " -> " << p.overlap_rms_after;
  // Same result on one thread.
  o.threads = 1;
  const Photometry q = EstimatePhotometry(c, s.frames, o);
  EXPECT_EQ(q.gain, p.gain);
  EXPECT_EQ(cv::norm(q.flat, p.flat, cv::NORM_INF), 0.0);
}

TEST(Photometry, LeavesAnEvenCaptureAlone) {
  const Scene s = MakeScene("off", false);
  const Photometry p = EstimatePhotometry(s.capture.info.camera, s.frames, PhotometryOptions());
  EXPECT_NEAR(p.corner_ratio, 1.0, 0.04);
  for (double g : p.gain) EXPECT_NEAR(g, 1.0, 0.03);
  // The renderer applies raw * gain / flat.
  MosaicRenderer r(s.capture.info.camera, s.frames, MosaicOptions());
  Photometry doubled;
  doubled.gain.assign(s.frames.size(), 2.0);
  const cv::Rect rect(r.width() / 2 - 20, r.height() / 2 - 20, 40, 40);
  const cv::Mat plain = r.Render(1.0, rect);
  r.SetPhotometry(doubled);
  const cv::Mat brighter = r.Render(1.0, rect);
  cv::Mat expected;
  plain.convertTo(expected, CV_32F, 2.0);
  cv::Mat got;
  brighter.convertTo(got, CV_32F);
  cv::Mat clipped = cv::min(expected, 255.0);
  EXPECT_LE(cv::norm(got, clipped, cv::NORM_INF), 1.01);
}

}  // namespace
}  // namespace mgps
