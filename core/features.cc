#include "core/features.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <sstream>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/options.h"
#include "core/sift_scale_space.h"

namespace mgps {
namespace {

constexpr char kFeatMagic[8] = {'M', 'G', 'P', 'S', 'F', 'E', 'A', 'T'};
constexpr uint32_t kFeatVersion = 1;
constexpr uint32_t kEncodingFloat = 0;
constexpr uint32_t kEncodingUint8 = 1;
constexpr float kUint8Scale = 512.0f;

void NormalizeRows(cv::Mat* m) {
  for (int r = 0; r < m->rows; ++r) {
    cv::Mat row = m->row(r);
    const double n = cv::norm(row);
    if (n > 0) row /= n;
  }
}

// Strongest first; ties broken by position and size so the choice is deterministic.
bool Stronger(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
  if (a.pt.x != b.pt.x) return a.pt.x < b.pt.x;
  return a.size < b.size;
}

// The `keep` strongest keypoints spread over a grid x grid tiling of a width x height image:
// each cell's strongest up to keep / grid^2, then the strongest of the rest.
std::vector<cv::KeyPoint> SpreadStrongest(std::vector<cv::KeyPoint> kps, size_t keep, int grid, int width,
                                          int height) {
  std::stable_sort(kps.begin(), kps.end(), Stronger);
  if (kps.size() <= keep) return kps;
  const size_t cells = static_cast<size_t>(grid) * grid;
  const size_t per_cell = keep / cells;
  std::vector<size_t> taken_in(cells, 0);
  std::vector<char> taken(kps.size(), 0);
  std::vector<cv::KeyPoint> out;
  out.reserve(keep);
  for (size_t i = 0; i < kps.size() && out.size() < keep; ++i) {
    const int cx = std::clamp(static_cast<int>(kps[i].pt.x * grid / std::max(1, width)), 0, grid - 1);
    const int cy = std::clamp(static_cast<int>(kps[i].pt.y * grid / std::max(1, height)), 0, grid - 1);
    size_t& n = taken_in[static_cast<size_t>(cy) * grid + cx];
    if (n < per_cell) {
      ++n;
      taken[i] = 1;
      out.push_back(kps[i]);
    }
  }
  for (size_t i = 0; i < kps.size() && out.size() < keep; ++i)
    if (!taken[i]) out.push_back(kps[i]);
  std::stable_sort(out.begin(), out.end(), Stronger);
  return out;
}

// Keypoints of the SIFT image (scale s of the full-resolution frame) in full-resolution pixels,
// less `offset` SIFT-image pixels, with their unit descriptors.
FeatureSet ToFeatureSet(const std::vector<cv::KeyPoint>& kps, const cv::Mat& desc, float s, float offset) {
  FeatureSet out;
  out.keypoints.reserve(kps.size());
  for (const cv::KeyPoint& k : kps) {
    Keypoint kp;
    // Pixel centres at integers: full = (small + 0.5) / s - 0.5.
    kp.x = (k.pt.x - offset + 0.5f) / s - 0.5f;
    kp.y = (k.pt.y - offset + 0.5f) / s - 0.5f;
    // OpenCV's degrees already turn with the x-right/y-down convention of Rigid2 (tested).
    kp.angle = static_cast<float>(k.angle * M_PI / 180.0);
    kp.angle = static_cast<float>(std::remainder(kp.angle, 2.0 * M_PI));
    kp.scale = k.size / s;
    kp.response = k.response;
    out.keypoints.push_back(kp);
  }
  desc.convertTo(out.descriptors, CV_32F);
  if (out.descriptors.empty()) out.descriptors = cv::Mat(0, 128, CV_32F);
  NormalizeRows(&out.descriptors);
  return out;
}

// What ExtractSift remembers per thread: how many frames in a row with `options` needed the
// adaptive pass. Only the work depends on it (the low pass first), never the features.
struct LowFirstMemo {
  SiftOptions options;
  int replaced_in_a_row = 0;
};
thread_local SiftPasses thread_passes;
// The low pass goes first after this many frames in a row needed it (on ground where only a
// few frames do, a blurred one say, the next frame seldom does).
constexpr int kLowFirstAfter = 2;
LowFirstMemo& ThreadMemo() {
  thread_local LowFirstMemo memo;
  return memo;
}

// How many of the keypoints OpenCV's SIFT found at the lowest threshold pass the first one
// (its test: |contrast| * layers >= threshold, the contrast kept as the response), with a
// little slack so that float rounding can only count more.
size_t CountAboveContrast(const std::vector<cv::KeyPoint>& kps, const SiftOptions& options) {
  const double bound = options.contrast_threshold * (1.0 - 1e-5);
  return static_cast<size_t>(std::count_if(kps.begin(), kps.end(), [&](const cv::KeyPoint& k) {
    return static_cast<double>(k.response) * options.octave_layers >= bound;
  }));
}

// The own scale space's descriptors sample every second pixel of their windows (the layers are
// blurred by 2 px and more): a third of the time of every pixel, within 0.999 in cosine of it
// (sift_scale_space_test).
constexpr int kOwnSampleStep = 2;

// SIFT on mgps's own scale space: the same contrast rule and keypoint choice as OpenCV's path,
// with the adaptive pass on the same pyramid. Without a budget (max_features 0) it counts and
// keeps oriented keypoints, as OpenCV's SIFT does; with one, the candidates are chosen before
// they are oriented and described. full_cols x full_rows: the frame before downscaling.
FeatureSet OwnSift(const cv::Mat& small, int full_cols, int full_rows, const SiftOptions& options) {
  const bool budget = options.max_features > 0;
  const SiftScaleSpace space(small, options.octave_layers, options.sigma, options.octaves);
  auto detect = [&](double contrast) {
    std::vector<cv::KeyPoint> found = space.Detect(contrast, options.edge_threshold);
    return budget ? found : space.Orient(found);
  };
  std::vector<cv::KeyPoint> kps = detect(options.contrast_threshold);
  const double mpx = 1e-6 * full_cols * full_rows;
  const size_t trigger = static_cast<size_t>(std::ceil(options.min_features_per_mpx * mpx));
  size_t wanted = static_cast<size_t>(std::ceil(options.min_features_per_mpx * options.adaptive_fill * mpx));
  if (budget) wanted = std::min<size_t>(wanted, options.max_features);
  if (kps.size() < trigger && kps.size() < wanted && options.min_contrast_threshold < options.contrast_threshold) {
    std::vector<cv::KeyPoint> all = detect(options.min_contrast_threshold);
    if (budget && options.keypoint_grid > 0) {
      all = SpreadStrongest(std::move(all), wanted, options.keypoint_grid, small.cols, small.rows);
    } else {
      std::stable_sort(all.begin(), all.end(), Stronger);
      if (all.size() > wanted) all.resize(wanted);
    }
    if (all.size() > kps.size()) kps = std::move(all);
  }
  if (budget) {
    const size_t keep = static_cast<size_t>(options.max_features);
    if (options.keypoint_grid > 0) {
      kps = SpreadStrongest(std::move(kps), keep, options.keypoint_grid, small.cols, small.rows);
    } else {
      std::stable_sort(kps.begin(), kps.end(), Stronger);
      if (kps.size() > keep) kps.resize(keep);
    }
    // A keypoint with several dominant orientations becomes several (as in OpenCV); the budget
    // keeps the strongest (a stable sort: the orientations of one point stay in bin order).
    kps = space.Orient(kps);
    std::stable_sort(kps.begin(), kps.end(), Stronger);
    if (kps.size() > keep) kps.resize(keep);
  }
  return ToFeatureSet(kps, space.Describe(kps, kOwnSampleStep), static_cast<float>(options.downscale), 0.0f);
}

}  // namespace

bool SiftOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "sift options: " << what << "\n";
    return false;
  };
  // Bounded above as well as below: a database records these and locate runs SIFT with them, so
  // a crafted file must not ask OpenCV for a 10^300 px blur or 2^31 pyramid layers.
  if (!(downscale >= 1.0 / 64 && downscale <= 2.0)) return fail("downscale must be in [1/64, 2]");
  if (max_features < 0) return fail("max_features must be >= 0");
  if (keypoint_grid < 0 || keypoint_grid > 64) return fail("keypoint_grid must be in [0, 64]");
  if (first_octave != -1 && first_octave != 0) return fail("first_octave must be -1 (OpenCV's SIFT) or 0");
  if (octaves < 0 || octaves > 16) return fail("octaves must be in [0, 16]");
  if (octaves != 0 && first_octave != 0) return fail("octaves needs first_octave 0 (OpenCV's SIFT computes all)");
  if (octave_layers < 1 || octave_layers > 16) return fail("octave_layers must be in [1, 16]");
  if (!(contrast_threshold > 0 && contrast_threshold <= 1)) return fail("contrast_threshold must be in (0, 1]");
  if (!(min_features_per_mpx >= 0 && min_features_per_mpx <= 1e6))
    return fail("min_features_per_mpx must be in [0, 1e6]");
  if (!(min_contrast_threshold > 0 && min_contrast_threshold <= 1))
    return fail("min_contrast_threshold must be in (0, 1]");
  if (!(adaptive_fill >= 1 && adaptive_fill <= 100)) return fail("adaptive_fill must be in [1, 100]");
  if (!(edge_threshold > 0 && edge_threshold <= 1e4)) return fail("edge_threshold must be in (0, 1e4]");
  if (!(sigma > 0 && sigma <= 16)) return fail("sigma must be in (0, 16]");
  return true;
}

void AddSiftFlags(ArgParser* p, SiftOptions* s) {
  p->Add("downscale", &s->downscale, "scale at which SIFT runs (keypoints at full resolution)");
  p->Add("max-features", &s->max_features, "keep at most this many strongest features (0 = all)");
  p->Add("keypoint-grid", &s->keypoint_grid,
         "spread the --max-features strongest over an N x N grid of the frame (0 = the strongest anywhere)");
  p->Add("first-octave", &s->first_octave,
         "-1: OpenCV's SIFT (first octave upsampled); 0: mgps's own, no upsampling, only kept keypoints described");
  p->Add("octaves", &s->octaves, "with --first-octave 0: octaves computed (0 = all)");
  p->Add("octave-layers", &s->octave_layers, "SIFT layers per octave");
  p->Add("contrast-threshold", &s->contrast_threshold, "SIFT contrast threshold");
  p->Add("min-features-per-mpx", &s->min_features_per_mpx,
         "adaptive contrast: lower the threshold of a frame with fewer keypoints per megapixel (0 = off)");
  p->Add("adaptive-fill", &s->adaptive_fill, "adaptive contrast: fill such a frame to this multiple of that count");
  p->Add("min-contrast-threshold", &s->min_contrast_threshold, "adaptive contrast: lowest threshold");
  p->Add("edge-threshold", &s->edge_threshold, "SIFT edge threshold");
  p->Add("sigma", &s->sigma, "SIFT base sigma");
}

const std::vector<std::string>& SiftFlagNames() {
  static const std::vector<std::string> names = {"downscale", "max-features", "keypoint-grid", "first-octave", "octaves", "octave-layers", "contrast-threshold",
                                                 "min-features-per-mpx", "adaptive-fill", "min-contrast-threshold",
                                                 "edge-threshold", "sigma"};
  return names;
}

bool SameSiftSettings(const SiftOptions& a, const SiftOptions& b) {
  return a.downscale == b.downscale && a.max_features == b.max_features && a.keypoint_grid == b.keypoint_grid &&
         a.first_octave == b.first_octave && a.octaves == b.octaves && a.octave_layers == b.octave_layers &&
         a.contrast_threshold == b.contrast_threshold && a.min_features_per_mpx == b.min_features_per_mpx &&
         a.adaptive_fill == b.adaptive_fill && a.min_contrast_threshold == b.min_contrast_threshold &&
         a.edge_threshold == b.edge_threshold && a.sigma == b.sigma;
}

std::string DescribeSift(const SiftOptions& s) {
  std::ostringstream t;
  t << "downscale " << s.downscale << ", max-features " << s.max_features << ", keypoint-grid " << s.keypoint_grid;
  if (s.first_octave != -1 || s.octaves != 0) t << ", first-octave " << s.first_octave << ", octaves " << s.octaves;
  t << ", octave-layers " << s.octave_layers
    << ", contrast-threshold " << s.contrast_threshold << ", min-features-per-mpx " << s.min_features_per_mpx
    << ", adaptive-fill " << s.adaptive_fill << ", min-contrast-threshold " << s.min_contrast_threshold
    << ", edge-threshold " << s.edge_threshold << ", sigma " << s.sigma;
  return t.str();
}

std::string SiftImageProblem(int width, int height, const SiftOptions& options) {
  const int min_side = static_cast<int>(std::ceil(kMinSiftSidePx / options.downscale));
  if (width >= min_side && height >= min_side) return "";
  std::ostringstream t;
  t << "image is " << width << "x" << height << " px, too small for SIFT (at least " << min_side
    << " px per side at downscale " << options.downscale << ")";
  return t.str();
}

SiftPasses ThreadSiftPasses() { return thread_passes; }

FeatureSet ExtractSift(const cv::Mat& gray, const SiftOptions& options) {
  CV_Assert(gray.channels() == 1);
  const std::string problem = SiftImageProblem(gray.cols, gray.rows, options);
  if (!problem.empty()) throw std::invalid_argument(problem);
  cv::Mat image8;
  if (gray.depth() == CV_16U) {
    gray.convertTo(image8, CV_8U, 1.0 / 257.0);
  } else {
    image8 = gray;
  }
  cv::Mat small;
  if (options.downscale == 1.0) {
    small = image8;
  } else {
    cv::resize(image8, small, cv::Size(), options.downscale, options.downscale,
               options.downscale < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  if (options.first_octave == 0) return OwnSift(small, image8.cols, image8.rows, options);
  const bool spread = options.max_features > 0 && options.keypoint_grid > 0;
  auto sift = cv::SIFT::create(spread ? 0 : options.max_features, options.octave_layers,
                               options.contrast_threshold, options.edge_threshold, options.sigma);
  // Adaptive contrast: a frame short of keypoints is detected again at the lowest threshold
  // and keeps its strongest keypoints up to the target (a second pass only on smooth ground).
  const double mpx = 1e-6 * image8.cols * image8.rows;
  const size_t trigger = static_cast<size_t>(std::ceil(options.min_features_per_mpx * mpx));
  size_t wanted = static_cast<size_t>(std::ceil(options.min_features_per_mpx * options.adaptive_fill * mpx));
  if (options.max_features > 0) wanted = std::min<size_t>(wanted, options.max_features);
  const bool adaptive = options.min_contrast_threshold < options.contrast_threshold;
  // The low pass: every keypoint at the lowest threshold, then the strongest up to the target
  // (spread over the grid with one). `found` gets how many of them pass the first threshold.
  auto low_pass = [&](size_t* found) {
    auto low = cv::SIFT::create(0, options.octave_layers, options.min_contrast_threshold,
                                options.edge_threshold, options.sigma);
    std::vector<cv::KeyPoint> all;
    low->detect(small, all);
    ++thread_passes.low;
    *found = CountAboveContrast(all, options);
    if (spread) {
      all = SpreadStrongest(std::move(all), wanted, options.keypoint_grid, small.cols, small.rows);
    } else {
      std::stable_sort(all.begin(), all.end(), Stronger);
      if (all.size() > wanted) all.resize(wanted);
    }
    return all;
  };
  std::vector<cv::KeyPoint> kps, all;
  cv::Mat desc;
  bool have_low = false, replaced = false;
  LowFirstMemo& memo = ThreadMemo();
  if (!SameSiftSettings(memo.options, options)) memo = LowFirstMemo{options, 0};
  if (adaptive && memo.replaced_in_a_row >= kLowFirstAfter) {
    // The last frames with these settings needed the low pass: run it first. OpenCV's keypoints
    // at the first threshold are those of the low pass whose contrast passes it, or fewer (the
    // same extrema, refined alike, with a stricter pixel test first), so when even that count
    // triggers the rule and the low pass keeps more, the first pass would change nothing.
    size_t above = 0;
    all = low_pass(&above);
    have_low = true;
    replaced = above < trigger && above < wanted && all.size() > above;
  }
  if (!replaced) {
    if (spread) {
      // Detect all, keep the spread strongest, describe only those.
      sift->detect(small, kps);
    } else {
      sift->detectAndCompute(small, cv::noArray(), kps, desc);
    }
    ++thread_passes.first;
    if (kps.size() < trigger && kps.size() < wanted && adaptive) {
      size_t above = 0;
      if (!have_low) all = low_pass(&above);
      replaced = all.size() > kps.size();
    }
  }
  if (replaced) {
    kps = std::move(all);
    desc.release();
    if (!spread) {
      auto low = cv::SIFT::create(0, options.octave_layers, options.min_contrast_threshold,
                                  options.edge_threshold, options.sigma);
      low->compute(small, kps, desc);
    }
  }
  memo.replaced_in_a_row = replaced ? memo.replaced_in_a_row + 1 : 0;
  if (spread && desc.empty() && !kps.empty()) {
    kps = SpreadStrongest(std::move(kps), static_cast<size_t>(options.max_features), options.keypoint_grid,
                          small.cols, small.rows);
    sift->compute(small, kps, desc);
  }

  // OpenCV's SIFT upsamples its first octave by 2 and halves the coordinates found there, which
  // puts every keypoint 0.25 input pixels right of and below the structure (measured on a
  // Gaussian blob, see features_test); take that off first, or it becomes a 0.5 px bias at full
  // resolution.
  constexpr float kOpenCvUpsamplingOffset = 0.25f;
  return ToFeatureSet(kps, desc, static_cast<float>(options.downscale), kOpenCvUpsamplingOffset);
}

void WriteFeatures(const std::string& path, const FeatureSet& features, uint32_t settings_tag) {
  const uint32_t n = static_cast<uint32_t>(features.keypoints.size());
  const uint32_t dim = static_cast<uint32_t>(features.descriptors.cols);
  if (static_cast<uint32_t>(features.descriptors.rows) != n)
    throw FileError(path, "descriptor rows do not match keypoint count");
  CV_Assert(features.descriptors.empty() || features.descriptors.type() == CV_32F);
  // uint8 when every value fits 512 * v in [0, 255] (SIFT clamps components at 0.2).
  bool fits_uint8 = true;
  for (int r = 0; r < features.descriptors.rows && fits_uint8; ++r) {
    const float* row = features.descriptors.ptr<float>(r);
    for (uint32_t c = 0; c < dim; ++c) {
      if (row[c] < 0.0f || row[c] * kUint8Scale > 255.5f) {
        fits_uint8 = false;
        break;
      }
    }
  }
  ByteWriter w;
  w.Put<uint32_t>(n);
  w.Put<uint32_t>(dim);
  w.Put<uint32_t>(fits_uint8 ? kEncodingUint8 : kEncodingFloat);
  w.Put<uint32_t>(settings_tag);
  for (const Keypoint& k : features.keypoints) {
    w.Put(k.x);
    w.Put(k.y);
    w.Put(k.angle);
    w.Put(k.scale);
    w.Put(k.response);
  }
  for (uint32_t r = 0; r < n; ++r) {
    const float* row = features.descriptors.ptr<float>(static_cast<int>(r));
    if (fits_uint8) {
      std::vector<uint8_t> q(dim);
      for (uint32_t c = 0; c < dim; ++c)
        q[c] = static_cast<uint8_t>(std::min(255.0f, std::round(row[c] * kUint8Scale)));
      w.PutBytes(q.data(), q.size());
    } else {
      w.PutBytes(row, dim * sizeof(float));
    }
  }
  WriteBinaryFile(path, kFeatMagic, kFeatVersion, w.bytes());
}

std::string KeypointProblem(const Keypoint& k) {
  if (!std::isfinite(k.x) || !std::isfinite(k.y) || !std::isfinite(k.angle) || !std::isfinite(k.scale) ||
      !std::isfinite(k.response))
    return "non-finite keypoint value";
  if (std::abs(k.x) > kMaxCoordinatePx || std::abs(k.y) > kMaxCoordinatePx)
    return "coordinates (" + std::to_string(k.x) + ", " + std::to_string(k.y) + ") beyond " +
           std::to_string(static_cast<long long>(kMaxCoordinatePx)) + " px";
  if (!(k.scale > 0)) return "scale " + std::to_string(k.scale) + " is not positive";
  return "";
}

uint32_t FeatureSettingsTag(const std::string& settings_text) {
  const uint64_t h = Fnv1a64(settings_text.data(), settings_text.size());
  const uint32_t tag = static_cast<uint32_t>(h ^ (h >> 32));
  return tag ? tag : 1;
}

FeatureFileInfo InspectFeatureFile(const std::string& path) {
  FeatureFileInfo info;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    info.problem = std::filesystem::exists(path, ec) ? "not a regular file" : "missing";
    return info;
  }
  const uintmax_t size = std::filesystem::file_size(path, ec);
  std::ifstream in(path, std::ios::binary);
  char head[kBinaryHeaderSize + 16];
  in.read(head, sizeof(head));
  if (ec || !in || static_cast<size_t>(in.gcount()) < sizeof(head)) {
    info.problem = "truncated";
    return info;
  }
  ByteReader r(path, head, sizeof(head));
  char magic[8];
  r.GetBytes(magic, 8);
  const uint32_t version = r.Get<uint32_t>(), flags = r.Get<uint32_t>();
  const uint64_t payload_size = r.Get<uint64_t>();
  r.Get<uint64_t>();  // checksum: only a full read can check it
  info.n = r.Get<uint32_t>();
  info.dim = r.Get<uint32_t>();
  const uint32_t encoding = r.Get<uint32_t>();
  info.settings_tag = r.Get<uint32_t>();
  const uint64_t value_size = encoding == kEncodingUint8 ? 1 : 4;
  if (std::memcmp(magic, kFeatMagic, 8) != 0) {
    info.problem = "not a MGPSFEAT file";
  } else if (version != kFeatVersion || flags != 0) {
    info.problem = "another format version or flags";
  } else if (payload_size != size - kBinaryHeaderSize) {
    info.problem = "truncated or trailing bytes";
  } else if ((encoding != kEncodingUint8 && encoding != kEncodingFloat) || info.dim > 4096 ||
             16 + uint64_t(info.n) * (5 * sizeof(float) + info.dim * value_size) != payload_size) {
    info.problem = "counts do not fit the payload";
  }
  return info;
}

FeatureSet ReadFeatures(const std::string& path, uint32_t* settings_tag) {
  const std::string payload = ReadBinaryFile(path, kFeatMagic, kFeatVersion, kFeatVersion);
  ByteReader r(path, payload.data(), payload.size());
  const uint32_t n = r.Get<uint32_t>();
  const uint32_t dim = r.Get<uint32_t>();
  const uint32_t encoding = r.Get<uint32_t>();
  const uint32_t tag = r.Get<uint32_t>();
  if (settings_tag) *settings_tag = tag;
  if (encoding != kEncodingFloat && encoding != kEncodingUint8)
    throw FileError(path, "unknown descriptor encoding " + std::to_string(encoding));
  // dim 0 only for an empty set: WriteFeatures writes it for a FeatureSet without descriptors.
  if ((dim == 0 && n != 0) || dim > 4096)
    throw FileError(path, "bad descriptor dimension " + std::to_string(dim));
  const uint64_t value_size = encoding == kEncodingUint8 ? 1 : 4;
  const uint64_t expected = uint64_t(n) * (5 * sizeof(float) + dim * value_size);
  if (expected != r.remaining())
    throw FileError(path, "size does not match " + std::to_string(n) + " features of dim " +
                              std::to_string(dim));
  FeatureSet out;
  out.keypoints.resize(n);
  for (Keypoint& k : out.keypoints) {
    k.x = r.Get<float>();
    k.y = r.Get<float>();
    k.angle = r.Get<float>();
    k.scale = r.Get<float>();
    k.response = r.Get<float>();
    const std::string problem = KeypointProblem(k);
    if (!problem.empty())
      throw FileError(path, "keypoint " + std::to_string(&k - out.keypoints.data()) + ": " + problem);
  }
  out.descriptors.create(static_cast<int>(n), static_cast<int>(dim), CV_32F);
  std::vector<uint8_t> q(dim);
  for (uint32_t i = 0; i < n; ++i) {
    float* row = out.descriptors.ptr<float>(static_cast<int>(i));
    if (encoding == kEncodingUint8) {
      r.GetBytes(q.data(), dim);
      for (uint32_t c = 0; c < dim; ++c) row[c] = q[c] / kUint8Scale;
    } else {
      r.GetBytes(row, dim * sizeof(float));
      for (uint32_t c = 0; c < dim; ++c)
        if (!std::isfinite(row[c]))
          throw FileError(path, "keypoint " + std::to_string(i) + ": non-finite descriptor value");
    }
  }
  if (encoding == kEncodingUint8) NormalizeRows(&out.descriptors);
  return out;
}

FeatureSet ExtractFrameFeatures(const std::string& image_path, const CameraModel& camera,
                                const SiftOptions& sift) {
  const cv::Mat image = ReadGrayImage(image_path);
  const std::string small = SiftImageProblem(image.cols, image.rows, sift);
  if (!small.empty()) throw FileError(image_path, small);
  if (image.cols != camera.width || image.rows != camera.height) {
    throw FileError(image_path, "image is " + std::to_string(image.cols) + "x" +
                                    std::to_string(image.rows) + ", the camera is " +
                                    std::to_string(camera.width) + "x" +
                                    std::to_string(camera.height));
  }
  FeatureSet features = ExtractSift(image, sift);
  if (camera.HasDistortion()) {
    for (Keypoint& k : features.keypoints) {
      const Eigen::Vector2d p = camera.Undistort(Eigen::Vector2d(k.x, k.y));
      k.x = static_cast<float>(p.x());
      k.y = static_cast<float>(p.y());
    }
  }
  return features;
}

std::string FeatureSettingsText(const SiftOptions& s, const CameraModel& c) {
  std::ostringstream t;
  t.precision(12);
  t << "mgps features v3\ndownscale " << s.downscale << "\nmax_features " << s.max_features;
  // Only when set, so that the settings of features made before the option still match.
  if (s.keypoint_grid != 0) t << "\nkeypoint_grid " << s.keypoint_grid;
  if (s.first_octave != -1) t << "\nfirst_octave " << s.first_octave;
  if (s.octaves != 0) t << "\noctaves " << s.octaves;
  t
    << "\noctave_layers " << s.octave_layers << "\ncontrast_threshold " << s.contrast_threshold
    << "\nmin_features_per_mpx " << s.min_features_per_mpx << "\nadaptive_fill " << s.adaptive_fill
    << "\nmin_contrast_threshold " << s.min_contrast_threshold
    << "\nedge_threshold " << s.edge_threshold << "\nsigma " << s.sigma << "\ncamera " << c.width
    << " " << c.height << " " << c.fx << " " << c.fy << " " << c.cx << " " << c.cy << " " << c.k1
    << " " << c.k2 << " " << c.p1 << " " << c.p2 << " " << c.k3 << "\n";
  return t.str();
}

}  // namespace mgps
