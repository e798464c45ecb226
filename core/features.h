// SIFT features of a frame and their `.feat` file.
//
// Paper settings (section "Database Construction"): OpenCV SIFT on the frame downscaled by 0.5,
// keypoints reported in full-resolution pixel coordinates, descriptors L2-normalised.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/csv.h"  // kMaxCoordinatePx

namespace mgps {

class ArgParser;

// One keypoint in full-resolution frame pixels (pixel centres at integers, x right, y down).
struct Keypoint {
  float x = 0.0f;
  float y = 0.0f;
  // Orientation in radians, counter-clockwise in x-right/y-down axes: rotating the frame content
  // by +a (p' = R(a) p) adds a to it.
  float angle = 0.0f;
  // Feature diameter in full-resolution pixels (OpenCV KeyPoint::size / downscale).
  float scale = 0.0f;
  // Detector response (DoG contrast).
  float response = 0.0f;
};

// The features of one frame: keypoints and a row of descriptor per keypoint.
struct FeatureSet {
  std::vector<Keypoint> keypoints;
  // N x D, CV_32F, each row of unit L2 norm (D = 128 for SIFT).
  cv::Mat descriptors;

  size_t size() const { return keypoints.size(); }
  int dim() const { return descriptors.cols; }
};

struct SiftOptions {
  // Frame scale at which SIFT runs (paper: 0.5); keypoints are mapped back to full resolution.
  double downscale = 0.5;
  // Keep at most this many strongest features (0 = all).
  int max_features = 0;
  // With max_features: 0 keeps the strongest of the whole frame (OpenCV's choice); N >= 1
  // spreads them over an N x N grid of the frame: each cell keeps its strongest up to
  // max_features / N^2, the rest of the budget goes to the strongest left anywhere. Descriptors
  // are computed for the kept keypoints only, so a frame of a few thousand keypoints pays for
  // a few hundred descriptors.
  int keypoint_grid = 0;
  // Where the scale space starts: -1 = OpenCV's SIFT, whose first octave is the SIFT image
  // upsampled by 2 (the paper's; the default); 0 = mgps's own scale space
  // (core/sift_scale_space.h) on the SIFT image itself, no upsampling: a quarter of the pixels
  // of OpenCV's first octave, the candidates chosen (max_features, keypoint_grid) before any is
  // oriented or described, descriptors sampled on every second pixel of their window, one
  // pyramid for the adaptive contrast pass as well. At downscale 0.5 its first octave is the
  // 640 x 512 image that OpenCV reaches at downscale 0.25 by upsampling a 320 x 256 one. Map and
  // queries must use the same value (the database records it).
  int first_octave = -1;
  // With first_octave 0: octaves computed (0 = all, down to 8 px on the shorter side). A fixed
  // camera height needs only the octaves of the map's keypoint scales.
  int octaves = 0;
  // Scale-space layers per octave (Lowe: 3).
  int octave_layers = 3;
  // DoG contrast threshold (OpenCV default 0.04).
  double contrast_threshold = 0.04;
  // Adaptive contrast for smooth ground: a frame with fewer keypoints than this many per
  // megapixel of the full-resolution frame is detected again at min_contrast_threshold and keeps
  // its strongest keypoints up to adaptive_fill times this count. The same rule serves map
  // images and queries; a frame above the trigger is unchanged (and costs nothing more).
  // 0 = off (a fixed threshold).
  double min_features_per_mpx = 500;
  // How far a triggered frame is filled, as a multiple of min_features_per_mpx (>= 1).
  double adaptive_fill = 2.0;
  // The lowest contrast threshold the adaptive rule goes to (SiftGPU's keypoints reach about
  // half of OpenCV's default; below a quarter of it noise keypoints dominate). At or above
  // contrast_threshold the rule is off.
  double min_contrast_threshold = 0.01;
  // Edge response threshold (OpenCV default 10).
  double edge_threshold = 10.0;
  // Gaussian sigma of the base octave (Lowe: 1.6).
  double sigma = 1.6;

  bool Check() const;
};

// Binds the SIFT flags (--downscale, --max-features, --keypoint-grid, --first-octave, --octaves,
// --octave-layers, --contrast-threshold, --edge-threshold, --sigma) of every stage that extracts
// features.
void AddSiftFlags(ArgParser* parser, SiftOptions* options);

// The names of the flags AddSiftFlags binds (to ask ArgParser::WasSet whether any was given).
const std::vector<std::string>& SiftFlagNames();
// True when a and b extract the same features.
bool SameSiftSettings(const SiftOptions& a, const SiftOptions& b);
// One line naming every setting, e.g. "downscale 0.5, contrast-threshold 0.04, ...".
std::string DescribeSift(const SiftOptions& s);

// The smallest image side SIFT runs on, px at the SIFT scale (options.downscale).
constexpr int kMinSiftSidePx = 16;
// Why SIFT cannot run on a width x height image ("" when it can): a side shorter than
// kMinSiftSidePx / downscale full-resolution pixels.
std::string SiftImageProblem(int width, int height, const SiftOptions& options);

// SIFT on an 8-bit (or 16-bit, scaled down) single-channel image. Deterministic whatever
// OpenCV's thread count: OpenCV sorts its keypoints by position, size and angle after its
// parallel detection, and the adaptive pass sorts by response with those as tie-breaks
// (features_test checks 1 against 4 OpenCV threads). Throws std::invalid_argument for an image SiftImageProblem refuses (callers that
// know the file check first and name it).
// On smooth ground OpenCV's path would detect twice (at contrast_threshold, then at
// min_contrast_threshold) and build its pyramid a third time to describe the kept keypoints.
// After two frames in a row on one thread that needed the low pass, ExtractSift runs
// it first and skips the first detection when the low one proves its outcome (the keypoints at
// contrast_threshold are those of the low pass above it, or fewer): the same features for a
// third less work.
FeatureSet ExtractSift(const cv::Mat& gray, const SiftOptions& options);

// The detections OpenCV's SIFT path of ExtractSift ran on this thread so far: at the first
// contrast threshold, and at the lowest (for tests and benchmarks).
struct SiftPasses {
  int64_t first = 0;
  int64_t low = 0;
};
SiftPasses ThreadSiftPasses();

// The features of one image file as every stage makes them: read, SIFT, keypoints undistorted
// to the camera's ideal pixels. Throws FileError naming the image when it cannot be read, is
// too small for SIFT or is not the camera's size.
FeatureSet ExtractFrameFeatures(const std::string& image_path, const CameraModel& camera,
                                const SiftOptions& sift);

// The text of WORK/features/settings.txt: the SIFT settings and the camera its .feat files were
// made with. A reader of .feat files compares it with its own settings (and its tag,
// FeatureSettingsTag, with each file's).
std::string FeatureSettingsText(const SiftOptions& sift, const CameraModel& camera);

// `.feat` file: the common header (magic "MGPSFEAT", version 1), then
//   uint32 n, uint32 dim, uint32 descriptor_encoding (0 = float32, 1 = uint8 of 512 * unit value),
//   uint32 settings_tag, n x {float x, y, angle, scale, response}, n x dim descriptor values.
// SIFT descriptors are stored as uint8 (their native precision in OpenCV); others as float32.
// settings_tag says which extraction settings made the file (the features stage stores
// FeatureSettingsTag of its settings text; 0 = not recorded).
void WriteFeatures(const std::string& path, const FeatureSet& features, uint32_t settings_tag = 0);
// Throws FileError on a missing, foreign, truncated, corrupt or wrong-version file, and on
// hostile values behind a valid checksum: a non-finite keypoint value or float32 descriptor
// value, |x| or |y| beyond kMaxCoordinatePx (core/csv.h), or a scale <= 0. n = 0 (a frame
// without keypoints, as ExtractSift gives for a blank image) is a valid empty set.
// *settings_tag, when given, gets the file's settings tag.
FeatureSet ReadFeatures(const std::string& path, uint32_t* settings_tag = nullptr);

// A nonzero 32-bit tag of a settings text (FNV-1a 64, folded), stored in each .feat.
uint32_t FeatureSettingsTag(const std::string& settings_text);

// What a .feat file's header says, read without its payload (48 bytes): magic, version, flags,
// the payload size against the file's size, the counts against the payload size, and the
// settings tag. problem is "" when all fit. Cheap enough to judge every cached file of a rerun.
struct FeatureFileInfo {
  std::string problem;
  uint32_t n = 0;
  uint32_t dim = 0;
  uint32_t settings_tag = 0;
};
FeatureFileInfo InspectFeatureFile(const std::string& path);

// Why a keypoint read from a file is unusable ("" when it is fine): a non-finite value,
// coordinates beyond kMaxCoordinatePx, or a scale that is not positive.
std::string KeypointProblem(const Keypoint& k);

}  // namespace mgps
