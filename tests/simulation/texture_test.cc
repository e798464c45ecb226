// Tests of the procedural ground textures (simulation/texture.h) and their rasteriser
// (simulation/texture_sheet.h): determinism, range, names, photo and worn textures, and the
// properties the localizer relies on, measured the way it sees the ground: SIFT (OpenCV
// defaults) on a 640 x 512 frame at 0.32 mm/px (the 1280 x 1024, 0.16 mm/px camera frame
// downscaled by 0.5), rendered with 2 x 2 supersampling.
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "simulation/texture.h"
#include "simulation/texture_sheet.h"
#include "tests/test_util.h"

namespace mgps {
namespace {

constexpr int kFrameWidth = 640;
constexpr int kFrameHeight = 512;
constexpr double kMmPerPx = 0.32;
constexpr int kSupersample = 2;
constexpr double kPi = 3.14159265358979323846;

// Where a frame lies on the ground: its centre (mm) and its rotation (x axis of the image
// turned by angle_rad from the world x axis).
struct FramePose {
  double center_x_mm = 0.0;
  double center_y_mm = 0.0;
  double angle_rad = 0.0;
};

// A frame at an arbitrary pose, with the sub-sample layout of RenderTexturePatch: pixel (i, j)
// averages the samples at (i + (a + 0.5) / ss, j + (b + 0.5) / ss) pixel units.
cv::Mat RenderFrame(const GroundTexture& texture, const FramePose& pose) {
  cv::Mat image(kFrameHeight, kFrameWidth, CV_8UC1);
  const double c = std::cos(pose.angle_rad);
  const double s = std::sin(pose.angle_rad);
  for (int j = 0; j < kFrameHeight; ++j) {
    for (int i = 0; i < kFrameWidth; ++i) {
      double sum = 0.0;
      for (int b = 0; b < kSupersample; ++b) {
        for (int a = 0; a < kSupersample; ++a) {
          const double u = (i + (a + 0.5) / kSupersample - 0.5 * kFrameWidth) * kMmPerPx;
          const double v = (j + (b + 0.5) / kSupersample - 0.5 * kFrameHeight) * kMmPerPx;
          sum += texture.Albedo(pose.center_x_mm + c * u - s * v, pose.center_y_mm + s * u + c * v);
        }
      }
      image.at<uint8_t>(j, i) =
          cv::saturate_cast<uint8_t>(std::lround(255.0 * sum / (kSupersample * kSupersample)));
    }
  }
  return image;
}

// Image point (OpenCV convention: pixel centres at integers) of a frame -> world (mm).
cv::Point2d WorldFromImage(const FramePose& pose, const cv::Point2d& p) {
  const double u = (p.x + 0.5 - 0.5 * kFrameWidth) * kMmPerPx;
  const double v = (p.y + 0.5 - 0.5 * kFrameHeight) * kMmPerPx;
  const double c = std::cos(pose.angle_rad);
  const double s = std::sin(pose.angle_rad);
  return {pose.center_x_mm + c * u - s * v, pose.center_y_mm + s * u + c * v};
}

// World (mm) -> image point of a frame.
cv::Point2d ImageFromWorld(const FramePose& pose, const cv::Point2d& w) {
  const double dx = w.x - pose.center_x_mm;
  const double dy = w.y - pose.center_y_mm;
  const double c = std::cos(pose.angle_rad);
  const double s = std::sin(pose.angle_rad);
  const double u = c * dx + s * dy;
  const double v = -s * dx + c * dy;
  return {u / kMmPerPx + 0.5 * kFrameWidth - 0.5, v / kMmPerPx + 0.5 * kFrameHeight - 0.5};
}

struct SiftFrame {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
};

SiftFrame DetectSift(const cv::Mat& image) {
  SiftFrame frame;
  cv::SIFT::create()->detectAndCompute(image, cv::noArray(), frame.keypoints, frame.descriptors);
  return frame;
}

// Verified match of frame b against frame a: ratio-test (0.8) matches, one per keypoint of a,
// then a RANSAC similarity (cv::estimateAffinePartial2D, 3 px) from b's image to a's image.
struct Verification {
  int inliers = 0;
  cv::Mat a_from_b;  // 2x3, empty when RANSAC failed
};

Verification Verify(const SiftFrame& a, const SiftFrame& b) {
  Verification result;
  if (a.keypoints.size() < 2 || b.keypoints.size() < 2) return result;
  std::vector<std::vector<cv::DMatch>> knn;
  cv::BFMatcher(cv::NORM_L2).knnMatch(b.descriptors, a.descriptors, knn, 2);
  // Ratio test, then one match per keypoint of a (the closest): without that, a "hub"
  // descriptor of a that many of b's keypoints pick lets RANSAC fit a degenerate zero-scale
  // similarity whose inliers all land on it.
  std::vector<const cv::DMatch*> best_for_a(a.keypoints.size(), nullptr);
  for (const auto& m : knn) {
    if (m.size() == 2 && m[0].distance < 0.8f * m[1].distance) {
      const cv::DMatch*& best = best_for_a[m[0].trainIdx];
      if (best == nullptr || m[0].distance < best->distance) best = &m[0];
    }
  }
  std::vector<cv::Point2f> from_b;
  std::vector<cv::Point2f> to_a;
  for (const cv::DMatch* m : best_for_a) {
    if (m == nullptr) continue;
    from_b.push_back(b.keypoints[m->queryIdx].pt);
    to_a.push_back(a.keypoints[m->trainIdx].pt);
  }
  if (from_b.size() < 3) return result;
  std::vector<uchar> inlier_mask;
  result.a_from_b = cv::estimateAffinePartial2D(from_b, to_a, inlier_mask, cv::RANSAC, 3.0);
  if (result.a_from_b.empty()) return result;
  result.inliers = cv::countNonZero(inlier_mask);
  return result;
}

// Largest distance (px) over a grid of frame-b points between the estimated and the true
// mapping into frame a.
double MaxTransferErrorPx(const cv::Mat& a_from_b, const FramePose& a, const FramePose& b) {
  double worst = 0.0;
  for (double y = 64.0; y < kFrameHeight; y += 128.0) {
    for (double x = 64.0; x < kFrameWidth; x += 128.0) {
      const cv::Point2d truth = ImageFromWorld(a, WorldFromImage(b, {x, y}));
      const double ex =
          a_from_b.at<double>(0, 0) * x + a_from_b.at<double>(0, 1) * y + a_from_b.at<double>(0, 2);
      const double ey =
          a_from_b.at<double>(1, 0) * x + a_from_b.at<double>(1, 1) * y + a_from_b.at<double>(1, 2);
      worst = std::max(worst, std::hypot(ex - truth.x, ey - truth.y));
    }
  }
  return worst;
}

bool IsHardFamily(TextureFamily family) {
  return family == TextureFamily::kWood || family == TextureFamily::kTiles;
}

// ---------------------------------------------------------------------------------------------

TEST(TextureFamilyNames, RoundTrip) {
  const std::vector<TextureFamily> families = AllTextureFamilies();
  ASSERT_EQ(families.size(), 7u);
  for (TextureFamily family : families) {
    EXPECT_EQ(ParseTextureFamily(TextureFamilyName(family)), family);
  }
  EXPECT_EQ(TextureFamilyName(TextureFamily::kCoarseAsphalt), "coarse-asphalt");
}

TEST(TextureFamilyNames, BadNameThrowsNamingTheValidOnes) {
  EXPECT_THROW(ParseTextureFamily("gravel"), std::invalid_argument);
  EXPECT_THROW(ParseTextureFamily(""), std::invalid_argument);
  EXPECT_THROW(ParseTextureFamily("Asphalt"), std::invalid_argument);
  try {
    ParseTextureFamily("gravel");
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("coarse-asphalt"), std::string::npos) << e.what();
  }
}

class FamilyTest : public ::testing::TestWithParam<TextureFamily> {};

std::string FamilyTestName(const ::testing::TestParamInfo<TextureFamily>& info) {
  std::string name = TextureFamilyName(info.param);
  for (char& c : name) {
    if (c == '-') c = '_';
  }
  return name;
}

TEST_P(FamilyTest, DeterministicPerSeed) {
  const auto a = MakeGroundTexture(GetParam(), 42);
  const auto b = MakeGroundTexture(GetParam(), 42);
  const auto other = MakeGroundTexture(GetParam(), 43);
  int differing = 0;
  constexpr int kPoints = 2000;
  for (int k = 0; k < kPoints; ++k) {
    // Spread over 40 m, including negative coordinates.
    const double x = -20000.0 + 20.011 * k;
    const double y = 15000.0 - 13.37 * k;
    ASSERT_EQ(a->Albedo(x, y), b->Albedo(x, y)) << "at " << x << ", " << y;
    if (std::fabs(a->Albedo(x, y) - other->Albedo(x, y)) > 1e-4f) ++differing;
  }
  EXPECT_GT(differing, kPoints * 3 / 4);
}

TEST_P(FamilyTest, ValuesInUnitRangeEverywhere) {
  const auto texture = MakeGroundTexture(GetParam(), 7);
  EXPECT_FALSE(texture->Bounds(nullptr, nullptr));
  // A dense local patch (every primitive's edges) and far-away points (large coordinates).
  for (int j = 0; j < 300; ++j) {
    for (int i = 0; i < 300; ++i) {
      const float v = texture->Albedo(i * 0.0731 - 3.0, j * 0.0693 - 2.0);
      ASSERT_TRUE(v >= 0.0f && v <= 1.0f) << v;
    }
  }
  for (double far : {1e6, -1e6, 3.3e8, -7.7e8}) {
    for (int k = 0; k < 200; ++k) {
      const float v = texture->Albedo(far + 0.37 * k, -far + 0.53 * k);
      ASSERT_TRUE(v >= 0.0f && v <= 1.0f) << v << " at " << far;
    }
  }
}

TEST_P(FamilyTest, YieldsSiftFeaturesInTheFamilysRange) {
  const auto texture = MakeGroundTexture(GetParam(), 3);
  const cv::Mat frame =
      RenderTexturePatch(*texture, 500.0, 300.0, kFrameWidth, kFrameHeight, kMmPerPx, kSupersample);
  const size_t count = DetectSift(frame).keypoints.size();
  // The bands of the brief (simulation/texture.h families): the hard cases have clearly fewer.
  size_t lo = 150;
  size_t hi = 5000;
  switch (GetParam()) {
    case TextureFamily::kAsphalt:
      lo = 800;
      hi = 2500;
      break;
    case TextureFamily::kWood:
      lo = 30;
      hi = 300;
      break;
    case TextureFamily::kTiles:
      lo = 100;
      hi = 1000;
      break;
    default:
      break;
  }
  EXPECT_GE(count, lo);
  EXPECT_LE(count, hi);
}

TEST_P(FamilyTest, OverlappingFramesMatchAndRecoverTheMotion) {
  const auto texture = MakeGroundTexture(GetParam(), 5);
  const FramePose a{1234.5, -678.9, 0.0};
  const FramePose b{a.center_x_mm + 60.3, a.center_y_mm + 25.7, 20.0 * kPi / 180.0};
  const Verification v =
      Verify(DetectSift(RenderFrame(*texture, a)), DetectSift(RenderFrame(*texture, b)));
  EXPECT_GE(v.inliers, IsHardFamily(GetParam()) ? 10 : 40);
  ASSERT_FALSE(v.a_from_b.empty());
  EXPECT_LT(MaxTransferErrorPx(v.a_from_b, a, b), 1.0);
}

TEST_P(FamilyTest, FarApartFramesDoNotMatch) {
  const auto texture = MakeGroundTexture(GetParam(), 5);
  const SiftFrame a = DetectSift(RenderFrame(*texture, {1234.5, -678.9, 0.0}));
  // 5 m away, and a second one along the other axis.
  EXPECT_LT(Verify(a, DetectSift(RenderFrame(*texture, {6234.5, -678.9, 0.0}))).inliers, 15);
  EXPECT_LT(Verify(a, DetectSift(RenderFrame(*texture, {1234.5, 4321.1, 0.35}))).inliers, 15);
}

INSTANTIATE_TEST_SUITE_P(AllFamilies, FamilyTest, ::testing::ValuesIn(AllTextureFamilies()),
                         FamilyTestName);

TEST(GroundTexture, WoodHasFewerFeaturesThanAsphalt) {
  auto count = [](TextureFamily family) {
    const auto texture = MakeGroundTexture(family, 9);
    return DetectSift(RenderTexturePatch(*texture, 0.0, 0.0, kFrameWidth, kFrameHeight, kMmPerPx,
                                         kSupersample))
        .keypoints.size();
  };
  EXPECT_LT(count(TextureFamily::kWood) * 4, count(TextureFamily::kAsphalt));
}

// ---------------------------------------------------------------------------------------------

TEST(RenderTexturePatch, RejectsBadArguments) {
  const auto texture = MakeGroundTexture(TextureFamily::kConcrete, 1);
  EXPECT_THROW(RenderTexturePatch(*texture, 0, 0, 0, 10, 0.1, 1), std::invalid_argument);
  EXPECT_THROW(RenderTexturePatch(*texture, 0, 0, 10, 10, 0.0, 1), std::invalid_argument);
  EXPECT_THROW(RenderTexturePatch(*texture, 0, 0, 10, 10, 0.1, 0), std::invalid_argument);
}

TEST(RenderTexturePatch, AgreesWithAnUnrotatedFrameAtTheSamePlace) {
  // The pixel-centre convention of the header: the helper above samples the same points.
  const auto texture = MakeGroundTexture(TextureFamily::kGranite, 2);
  const FramePose pose{100.0, 200.0, 0.0};
  const cv::Mat patch =
      RenderTexturePatch(*texture, pose.center_x_mm - 0.5 * kFrameWidth * kMmPerPx,
                         pose.center_y_mm - 0.5 * kFrameHeight * kMmPerPx, kFrameWidth,
                         kFrameHeight, kMmPerPx, kSupersample);
  EXPECT_LE(cv::norm(patch, RenderFrame(*texture, pose), cv::NORM_INF), 1.0);
}

TEST(RenderContactSheet, HasOneTilePerFamily) {
  const cv::Mat sheet = RenderContactSheet(1, 64, 0.32);
  EXPECT_EQ(sheet.type(), CV_8UC1);
  EXPECT_GE(sheet.cols, 4 * 64);
  EXPECT_GE(sheet.rows, 2 * 64);
}

// ---------------------------------------------------------------------------------------------

class PhotoTextureTest : public ::mgps::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    // 8 x 6 photo: value = 10 * col + 30 * row.
    photo_ = cv::Mat(6, 8, CV_8UC1);
    for (int r = 0; r < photo_.rows; ++r) {
      for (int c = 0; c < photo_.cols; ++c) photo_.at<uint8_t>(r, c) = 10 * c + 30 * r;
    }
    path_ = (dir_ / "ground.png").string();
    ASSERT_TRUE(cv::imwrite(path_, photo_));
  }

  std::string path_;
  cv::Mat photo_;
};

TEST_F(PhotoTextureTest, BilinearBetweenPixelCentresEdgeValueOutside) {
  constexpr double kMm = 0.5;
  const auto texture = MakePhotoTexture(path_, kMm);
  double width = 0.0;
  double height = 0.0;
  ASSERT_TRUE(texture->Bounds(&width, &height));
  EXPECT_DOUBLE_EQ(width, 8 * kMm);
  EXPECT_DOUBLE_EQ(height, 6 * kMm);
  // Pixel centres reproduce the photo.
  for (int r = 0; r < photo_.rows; ++r) {
    for (int c = 0; c < photo_.cols; ++c) {
      EXPECT_NEAR(texture->Albedo((c + 0.5) * kMm, (r + 0.5) * kMm),
                  photo_.at<uint8_t>(r, c) / 255.0, 1e-6);
    }
  }
  // Half-way between pixel centres (2,1), (3,1), (2,2), (3,2): mean of the four.
  EXPECT_NEAR(texture->Albedo(3.0 * kMm, 2.0 * kMm), (25.0 + 30.0 * 1.5) / 255.0, 1e-6);
  // Outside the photo: the nearest edge value.
  EXPECT_NEAR(texture->Albedo(-100.0, -100.0), photo_.at<uint8_t>(0, 0) / 255.0, 1e-6);
  EXPECT_NEAR(texture->Albedo(1000.0, 0.25), photo_.at<uint8_t>(0, 7) / 255.0, 1e-6);
  EXPECT_NEAR(texture->Albedo(1.25, 1000.0), photo_.at<uint8_t>(5, 2) / 255.0, 1e-6);
  // Rendering at the photo's own scale without supersampling gives the photo back.
  const cv::Mat rendered = RenderTexturePatch(*texture, 0.0, 0.0, 8, 6, kMm, 1);
  EXPECT_EQ(cv::norm(rendered, photo_, cv::NORM_INF), 0.0);
}

TEST_F(PhotoTextureTest, MissingFileThrowsNamingIt) {
  const std::string missing = (dir_ / "no_such_photo.png").string();
  EXPECT_THROW(MakePhotoTexture(missing, 0.1), std::runtime_error);
  try {
    MakePhotoTexture(missing, 0.1);
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_photo.png"), std::string::npos) << e.what();
  }
  EXPECT_THROW(MakePhotoTexture(path_, 0.0), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------

TEST(WearOptions, CheckNamesTheBadField) {
  EXPECT_TRUE(WearOptions().Check());
  WearOptions bad_scratches;
  bad_scratches.scratches_per_m2 = -1.0;
  EXPECT_FALSE(bad_scratches.Check());
  WearOptions bad_dirt;
  bad_dirt.dirt_per_m2 = std::nan("");
  ::testing::internal::CaptureStderr();
  EXPECT_FALSE(bad_dirt.Check());
  EXPECT_NE(::testing::internal::GetCapturedStderr().find("dirt_per_m2"), std::string::npos);
  EXPECT_THROW(MakeWornTexture(MakeGroundTexture(TextureFamily::kTiles, 1), bad_dirt),
               std::invalid_argument);
}

TEST(WornTexture, SparseDeterministicWearOnTopOfTheBase) {
  WearOptions options;
  options.scratches_per_m2 = 200.0;
  options.dirt_per_m2 = 100.0;
  options.seed = 77;
  const auto base = MakeGroundTexture(TextureFamily::kTiles, 4);
  const auto worn = MakeWornTexture(MakeGroundTexture(TextureFamily::kTiles, 4), options);
  const auto again = MakeWornTexture(MakeGroundTexture(TextureFamily::kTiles, 4), options);
  WearOptions none;
  none.scratches_per_m2 = 0.0;
  none.dirt_per_m2 = 0.0;
  const auto clean = MakeWornTexture(MakeGroundTexture(TextureFamily::kTiles, 4), none);
  // 1 m x 1 m at 1 mm steps.
  int changed = 0;
  int total = 0;
  for (int j = 0; j < 1000; ++j) {
    for (int i = 0; i < 1000; ++i) {
      const double x = i + 0.25;
      const double y = j + 0.75;
      const float b = base->Albedo(x, y);
      const float w = worn->Albedo(x, y);
      ASSERT_EQ(w, again->Albedo(x, y));
      ASSERT_EQ(clean->Albedo(x, y), b);
      ASSERT_TRUE(w >= 0.0f && w <= 1.0f);
      if (std::fabs(w - b) > 0.01f) ++changed;
      ++total;
    }
  }
  // Wear is there but sparse.
  EXPECT_GT(changed, total / 1000);
  EXPECT_LT(changed, total / 5);
}

}  // namespace
}  // namespace mgps
