#include "database/localizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <iterator>
#include <iostream>
#include <limits>
#include <set>
#include <unordered_map>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>

#include <opencv2/imgproc.hpp>

#include "core/deblur.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/rigid_fit.h"
#include "database/descriptor_index.h"

namespace mgps {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// log10 P(X >= k) for X ~ Poisson(lambda), summed in log space (k small, lambda tiny or not).
double Log10PoissonTail(double lambda, int k) {
  if (k <= 0) return 0.0;
  if (lambda <= 0) return -300.0;
  // P(X >= k) = 1 - sum_{i<k} p_i; for the regime of interest (lambda << k) sum the tail terms.
  double log_p = -lambda + k * std::log(lambda) - std::lgamma(k + 1.0);
  double sum = 0, term = 1;
  for (int i = k; i < k + 200; ++i) {
    sum += term;
    term *= lambda / (i + 1);
    if (term < 1e-16 * sum) break;
  }
  return std::min(0.0, (log_p + std::log(sum)) / std::log(10.0));
}

// The grid cell of a coordinate; coordinates beyond any map (hostile input) are clamped and NaN
// goes to the lowest cell, so the cast is always defined and cells fit the 32 bits of CellKey.
int64_t CellOf(double v, double cell) {
  const double q = v / cell;
  if (!(q >= -1e9)) return static_cast<int64_t>(-1e9);
  return static_cast<int64_t>(std::floor(std::min(q, 1e9)));
}

int64_t CellKey(int64_t i, int64_t j) {
  return static_cast<int64_t>((static_cast<uint64_t>(j) << 32) | (static_cast<uint64_t>(i) & 0xffffffffull));
}

// log10 P(X >= k) for X ~ Binomial(n, 1/2).
double Log10HalfBinomialTail(int n, int k) {
  if (k <= 0) return 0.0;
  if (k > n) return -300.0;
  double sum = 0;
  const double log_half_n = n * std::log(0.5);
  for (int i = k; i <= n; ++i)
    sum += std::exp(std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) + log_half_n);
  return sum > 0 ? std::min(0.0, std::log10(sum)) : -300.0;
}

}  // namespace

bool LocateOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "locate: " << what << "\n";
    return false;
  };
  const LocateSearchOptions& s = search;
  if (s.kdtree_leaf_size < 1 || s.kdtree_leaf_size > 10000) return fail("kdtree-leaf-size must be in [1, 10000]");
  if (s.leaves < 0) return fail("search-leaves must be >= 0 (0 = exact)");
  if (s.neighbours < 1 || s.neighbours > 64) return fail("neighbours must be in [1, 64]");
  if (!(s.scale_margin >= 0 && s.scale_margin < 1)) return fail("scale-margin must be in [0, 1)");
  const LocateVoteOptions& v = vote;
  // Bounded so that map / cell_px stays a small cell count (1e-300 overflowed the grid keys).
  if (!(v.cell_px >= 1 && v.cell_px <= 1e6)) return fail("cell-px must be in [1, 1e6] px");
  if (!(v.max_scale_change >= 0 && v.max_scale_change <= 0.5)) return fail("max-scale-change must be in [0, 0.5]");
  if (!(v.scale_step > 0.001 && v.scale_step <= 0.5)) return fail("scale-step must be in (0.001, 0.5]");
  if (!(v.max_scale_ratio_error > 0)) return fail("max-scale-ratio-error must be positive");
  if (v.candidate_peaks < 1) return fail("candidate-peaks must be >= 1");
  if (v.peak_neighbourhood < 0 || v.peak_neighbourhood > 5) return fail("peak-neighbourhood must be in [0, 5]");
  const LocateVerifyOptions& r = verify;
  if (!(r.max_perspective >= 0 && r.max_perspective < 0.5)) return fail("max-perspective must be in [0, 0.5)");
  if (!(r.early_stop_ratio == 0 || (r.early_stop_ratio >= 1 && r.early_stop_ratio <= 1000)))
    return fail("early-stop-ratio must be 0 (off) or in [1, 1000]");
  if (!(r.ransac_threshold_px > 0)) return fail("ransac-threshold must be positive");
  if (r.ransac_iterations < 1) return fail("ransac-iterations must be >= 1");
  if (!(r.max_angle_error_deg > 0)) return fail("max-angle-error-deg must be positive");
  const LocateVerdictOptions& d = verdict;
  if (d.min_inliers < 3) return fail("min-inliers must be >= 3");
  if (!(d.max_rms_px > 0)) return fail("max-rms must be positive");
  if (!(d.min_distinctness >= 1)) return fail("min-distinctness must be >= 1");
  if (!(d.min_own_distinctness >= 1)) return fail("min-own-distinctness must be >= 1");
  if (!(d.max_log10_split <= 0)) return fail("max-log10-split must be <= 0");
  const LocateRetryOptions& t = retry;
  if (t.max_features < 0) return fail("retry-max-features must be >= 0");
  if (!(t.deblur_px >= 0 && t.deblur_px <= 100)) return fail("deblur-px must be in [0, 100] (0 = off)");
  if (!(t.deblur_long_px >= 0 && t.deblur_long_px <= 100)) return fail("deblur-long-px must be in [0, 100] (0 = off)");
  if (t.deblur_directions < 0 || t.deblur_directions > 36) return fail("deblur-directions must be in [0, 36]");
  if (!(t.deblur_nsr > 0 && t.deblur_nsr < 10)) return fail("deblur-nsr must be in (0, 10)");
  if (!(t.soft_nsr >= 0 && t.soft_nsr < 10)) return fail("deblur-soft-nsr must be in [0, 10) (0 = off)");
  if (t.soft_directions < 0 || t.soft_directions > 36) return fail("deblur-soft-directions must be in [0, 36]");
  if (!(query_adaptive_fill == 0 || (query_adaptive_fill >= 1 && query_adaptive_fill <= 100)))
    return fail("query-adaptive-fill must be 0 (the map's) or in [1, 100]");
  if (!(query_min_contrast_threshold >= 0 && query_min_contrast_threshold <= 1))
    return fail("query-min-contrast-threshold must be in [0, 1] (0 = the map's)");
  return sift.Check();
}

SiftOptions LocateOptions::QuerySift() const {
  SiftOptions q = sift;
  if (query_adaptive_fill > 0) q.adaptive_fill = std::max(q.adaptive_fill, query_adaptive_fill);
  if (query_min_contrast_threshold > 0)
    q.min_contrast_threshold = std::min(q.min_contrast_threshold, query_min_contrast_threshold);
  return q;
}

struct Localizer::Index {
  int begin = 0;
  int size = 0;
  std::unique_ptr<DescriptorIndex> index;
};

Localizer::Localizer(const MapDatabase& db, const LocateOptions& options, double searched_area_m2)
    : db_(db), options_(options) {
  if (!options_.Check()) throw UsageError("locate: invalid options (see message above)");
  const auto t0 = Clock::now();
  CV_Assert(db.descriptors.isContinuous() && db.descriptors.type() == CV_32F);
  for (int g = 0; g < db.num_groups(); ++g) {
    auto idx = std::make_unique<Index>();
    idx->begin = static_cast<int>(db.group_begin[g]);
    idx->size = static_cast<int>(db.group_begin[g + 1] - db.group_begin[g]);
    if (idx->size > 0)
      idx->index = std::make_unique<DescriptorIndex>(db.descriptors.ptr<float>(idx->begin), idx->size, db.dims,
                                                     options_.search.kdtree_leaf_size);
    // A bounded search scans a uint8 database's own codes (a quarter of the bytes).
    if (idx->index && options_.search.leaves > 0 && options_.search.codes && db.encoding == DescriptorEncoding::kUint8 &&
        static_cast<int>(db.quant_offset.size()) == db.dims && static_cast<int>(db.quant_step.size()) == db.dims)
      idx->index->UseCodes(db.quant_offset.data(), db.quant_step.data());
    groups_.push_back(std::move(idx));
  }
  const double area_m2 = searched_area_m2 > 0 ? searched_area_m2 : db.CoveredAreaM2();
  double x0, y0, x1, y1;
  db.Bounds(&x0, &y0, &x1, &y1);
  map_area_px2_ = area_m2 > 0 ? area_m2 * 1e6 / (db.mm_per_px * db.mm_per_px)
                              : std::max(1.0, (x1 - x0) * (y1 - y0));
  // Scale hypotheses 1 + k * step covering [1 - max_scale_change, 1 + max_scale_change].
  const int k = options_.vote.max_scale_change > 0
                    ? static_cast<int>(std::ceil(options_.vote.max_scale_change / options_.vote.scale_step - 1e-9))
                    : 0;
  for (int i = -k; i <= k; ++i) scales_.push_back(1.0 + i * options_.vote.max_scale_change / std::max(k, 1));
  unit_scale_index_ = k;
  index_seconds_ = Since(t0);
}

Localizer::~Localizer() = default;

int64_t Localizer::MaxQueryPixels(const CameraModel* camera) const {
  const int64_t w = camera ? camera->width : db_.frame_width, h = camera ? camera->height : db_.frame_height;
  return w > 0 && h > 0 ? kMaxQueryAreaFactor * w * h : kMaxQueryPixelsUnknownFrame;
}

std::string Localizer::QueryImageProblem(int width, int height, const CameraModel* camera) const {
  const std::string size = std::to_string(width) + "x" + std::to_string(height);
  const int w = camera ? camera->width : db_.frame_width, h = camera ? camera->height : db_.frame_height;
  if (int64_t(width) * height > MaxQueryPixels(camera))
    return "image is " + size + " px, more than the " + std::to_string(MaxQueryPixels(camera)) + " px allowed" +
           (w > 0 && h > 0 ? " (" + std::to_string(kMaxQueryAreaFactor) + " times the " + (camera ? "camera's " : "map's ") +
                                 std::to_string(w) + "x" + std::to_string(h) + " frames)"
                           : std::string());
  if (w > 0 && h > 0 && (width != w || height != h))
    return "image is " + size + " px, " + (camera ? "the camera's" : "the map's") + " frames are " +
           std::to_string(w) + "x" + std::to_string(h);
  return SiftImageProblem(width, height, options_.sift);
}

cv::Mat Localizer::ReadQueryImage(const std::string& path, const CameraModel* camera) const {
  int peek_w = 0, peek_h = 0;
  if (PeekImageSize(path, &peek_w, &peek_h)) {
    // Before decoding: a small file can declare a huge image.
    const std::string problem = QueryImageProblem(peek_w, peek_h, camera);
    if (!problem.empty()) throw QueryImageError(path, problem);
  }
  const cv::Mat image = ReadGrayImage(path, MaxQueryPixels(camera));
  const std::string problem = QueryImageProblem(image.cols, image.rows, camera);
  if (!problem.empty()) throw QueryImageError(path, problem);
  return image;
}

FeatureSet QueryFeatures(const cv::Mat& image, const SiftOptions& sift, const CameraModel* camera,
                         const cv::Rect& region) {
  const bool part = region.area() > 0;
  FeatureSet f = ExtractSift(part ? image(region) : image, sift);
  if (part) {
    for (Keypoint& k : f.keypoints) {
      k.x += static_cast<float>(region.x);
      k.y += static_cast<float>(region.y);
    }
  }
  if (camera && camera->HasDistortion()) {
    for (Keypoint& k : f.keypoints) {
      const Eigen::Vector2d p = camera->Undistort(Eigen::Vector2d(k.x, k.y));
      k.x = static_cast<float>(p.x());
      k.y = static_cast<float>(p.y());
    }
  }
  return f;
}

LocateResult Localizer::LocateImage(const std::string& path, const CameraModel* camera, VoteMap* votes) const {
  const auto t0 = Clock::now();
  const cv::Mat image = ReadQueryImage(path, camera);
  const double t_read = Since(t0);
  LocateResult r = LocateFrame(image, camera, votes);
  r.timings.features += t_read;
  r.timings.total += t_read;
  return r;
}

LocateResult Localizer::LocateFrame(const cv::Mat& image, const CameraModel* camera, VoteMap* votes,
                                    const FeatureSet* features) const {
  // The votes of the attempt whose result is reported (the first, unless a retry localizes).
  VoteMap first_votes, retry_votes;
  const SiftOptions first_sift = options_.QuerySift();
  // Retries keep more keypoints where the map's cap limits the query (retry.max_features).
  SiftOptions retry_sift = first_sift;
  const bool wider = first_sift.max_features > 0 && options_.retry.max_features > first_sift.max_features;
  if (wider) {
    retry_sift.max_features = options_.retry.max_features;
    // A frame with fewer keypoints than that at the contrast threshold is detected again at the
    // lowest one and filled to as many (the adaptive rule, triggered at that count).
    const double mpx = 1e-6 * image.cols * image.rows;
    if (mpx > 0)
      retry_sift.min_features_per_mpx = std::max(retry_sift.min_features_per_mpx, options_.retry.max_features / mpx);
  }
  auto once = [&](const cv::Mat& gray, VoteMap* attempt_votes, const FeatureSet* known, const SiftOptions& sift) {
    const auto t0 = Clock::now();
    const FeatureSet f = known ? FeatureSet() : QueryFeatures(gray, sift, camera);
    const double t_features = Since(t0);
    if (attempt_votes) *attempt_votes = VoteMap();
    LocateResult r = Locate(known ? *known : f, attempt_votes, image.size());
    r.timings.features = t_features;
    r.timings.total += t_features;
    return r;
  };
  LocateResult r = once(image, votes ? &first_votes : nullptr, features, first_sift);
  if (votes) *votes = first_votes;
  if (r.localized) return r;
  // The retries: with more keypoints as it is (when wider), then the rounds of deconvolution
  // (DeblurRounds), each along its directions in turn from the weakest-gradient direction; each
  // attempt is judged with the chance of all the attempts.
  const std::vector<DeblurRound> rounds = DeblurRounds(options_.retry);
  int total = wider ? 1 : 0;
  for (const DeblurRound& round : rounds) total += round.directions;
  if (total == 0) return r;
  const auto t0 = Clock::now();
  const double first = rounds.empty() ? 0.0 : WeakestGradientDirection(image);
  LocateTimings spent = r.timings;
  spent.features += Since(t0);
  spent.total += Since(t0);
  const double log10_attempts = std::log10(1.0 + total);
  // One attempt on `gray` (deblur_deg: its direction in degrees, or negative: as it is); true
  // when it localizes the frame, in r.
  auto attempt = [&](const cv::Mat& gray, double deblur_deg, double t_deblur) {
    LocateResult retry = once(gray, votes ? &retry_votes : nullptr, nullptr, retry_sift);
    retry.timings.features += t_deblur;
    retry.timings.total += t_deblur;
    spent += retry.timings;
    if (!(retry.localized && retry.log10_nfa + log10_attempts <= options_.verdict.max_log10_nfa)) return false;
    if (deblur_deg >= 0) retry.deblur_deg = deblur_deg;
    retry.timings = spent;
    if (votes) *votes = retry_votes;
    r = std::move(retry);
    return true;
  };
  if (wider && attempt(image, -1, 0)) return r;
  for (const DeblurRound& round : rounds) {
    for (int j = 0; j < round.directions; ++j) {
      const double angle = std::fmod(first + j * M_PI / round.directions, M_PI);
      const auto t1 = Clock::now();
      const cv::Mat sharp =
          RemoveLineBlur(image, Eigen::Vector2d(std::cos(angle), std::sin(angle)), round.length_px, round.nsr);
      if (attempt(sharp, angle * 180.0 / M_PI, Since(t1))) return r;
    }
  }
  r.timings = spent;
  return r;
}

std::vector<DeblurRound> DeblurRounds(const LocateRetryOptions& o) {
  std::vector<DeblurRound> rounds;
  if (!(o.deblur_px > 0) || o.deblur_directions <= 0) return rounds;
  std::vector<double> lengths = {o.deblur_px};
  if (o.deblur_long_px > 0) lengths.push_back(o.deblur_long_px);
  for (double length : lengths) rounds.push_back({length, o.deblur_nsr, o.deblur_directions});
  if (o.soft_nsr > 0 && o.soft_nsr != o.deblur_nsr && o.soft_directions > 0)
    for (double length : lengths) rounds.push_back({length, o.soft_nsr, o.soft_directions});
  return rounds;
}

namespace {

Eigen::Vector2d ApplyHomography(const Eigen::Matrix3d& h, const Eigen::Vector2d& p) {
  const Eigen::Vector3d q = h * p.homogeneous();
  return q.head<2>() / q.z();
}

Eigen::Matrix3d SimilarityMatrix(const Sim2& s) { return s.ToMatrix(); }

// The largest relative scale change the homography's perspective row makes between the frame
// centre and the frame's corners (0 for an affine map).
double PerspectiveChange(const Eigen::Matrix3d& h, const Eigen::Vector2d& centre) {
  const double wc = h.row(2).dot(centre.homogeneous());
  double worst = 0;
  for (double sx : {-1.0, 1.0})
    for (double sy : {-1.0, 1.0}) {
      const Eigen::Vector2d corner(centre.x() * (1 + sx), centre.y() * (1 + sy));
      worst = std::max(worst, std::abs(h.row(2).dot(corner.homogeneous()) / wc - 1.0));
    }
  return worst;
}

// Least-squares homography dst ~ H src on >= 4 points (normalised DLT and refinement,
// OpenCV's method 0); empty when degenerate.
Eigen::Matrix3d FitHomography(const std::vector<Eigen::Vector2d>& src,
                              const std::vector<Eigen::Vector2d>& dst, bool* ok) {
  std::vector<cv::Point2d> a, b;
  for (size_t i = 0; i < src.size(); ++i) {
    a.emplace_back(src[i].x(), src[i].y());
    b.emplace_back(dst[i].x(), dst[i].y());
  }
  const cv::Mat h = cv::findHomography(a, b, 0);
  Eigen::Matrix3d out = Eigen::Matrix3d::Identity();
  *ok = !h.empty() && std::abs(h.at<double>(2, 2)) > 1e-12;
  if (!*ok) return out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = h.at<double>(r, c) / h.at<double>(2, 2);
  *ok = out.allFinite();
  return out;
}

}  // namespace

Rigid2 PoseHypothesis::RigidAt(const Eigen::Vector2d& centre, double* scale) const {
  const Eigen::Vector2d m = ApplyHomography(map_from_frame, centre);
  // Jacobian of the homography at the centre.
  const Eigen::Vector3d q = map_from_frame * centre.homogeneous();
  Eigen::Matrix2d j;
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 2; ++c)
      j(r, c) = (map_from_frame(r, c) * q.z() - q(r) * map_from_frame(2, c)) / (q.z() * q.z());
  const double theta = std::atan2(j(1, 0) - j(0, 1), j(0, 0) + j(1, 1));
  if (scale) *scale = std::sqrt(std::abs(j.determinant()));
  Rigid2 rigid(theta, Eigen::Vector2d::Zero());
  rigid.t = m - rigid.R() * centre;
  return rigid;
}

cv::Mat Localizer::Project(const FeatureSet& query) const {
  if (query.dim() != db_.basis.input_dim())
    throw UsageError("locate: query descriptors have " + std::to_string(query.dim()) +
                     " dimensions, the database basis expects " + std::to_string(db_.basis.input_dim()));
  return db_.basis.Project(query.descriptors, db_.dims);
}

std::vector<MapMatch> Localizer::Search(const FeatureSet& query, const cv::Mat& projected) const {
  const int n = static_cast<int>(query.size());
  const int k = options_.search.neighbours;
  // A feature's map scale is its query scale times the frame scale, which may differ from 1 by
  // max_scale_change: search every group that range (widened by scale_margin) reaches.
  const double lo = (1.0 - options_.vote.max_scale_change) * (1.0 - options_.search.scale_margin);
  const double hi = (1.0 + options_.vote.max_scale_change) * (1.0 + options_.search.scale_margin);
  std::vector<MapMatch> out;
  out.reserve(static_cast<size_t>(n) * k);
  std::vector<Neighbour> found;
  std::vector<const DescriptorIndex*> trees;
  std::vector<int> offsets;
  for (int i = 0; i < n; ++i) {
    const float s = query.keypoints[i].scale;
    const int g0 = db_.GroupOfScale(static_cast<float>(s * lo));
    const int g1 = db_.GroupOfScale(static_cast<float>(s * hi));
    // The k nearest map features over the groups it is searched in, in one search whose budget
    // of leaves the groups share.
    trees.clear();
    offsets.clear();
    for (int g = g0; g <= g1; ++g) {
      if (!groups_[g]->index) continue;
      trees.push_back(groups_[g]->index.get());
      offsets.push_back(groups_[g]->begin);
    }
    DescriptorIndex::SearchJoint(trees, offsets, projected.ptr<float>(i), k, options_.search.leaves, &found);
    // Nearest first, ties by map feature.
    for (const Neighbour& f : found) out.push_back({i, f.index, f.distance2});
  }
  return out;
}

namespace {

// The rotation and scale ratio (the matrix left to MatchGeometries).
MatchGeometry GeometryOf(const Keypoint& k, const DatabaseFeature& d) {
  MatchGeometry g;
  g.rotation = WrapAngle(d.angle - k.angle);
  g.scale_ratio = k.scale > 0 ? d.scale / k.scale : 0.0;
  return g;
}

// Where the match puts the frame centre at frame scale s (rotation: the match's
// MatchGeometry::rotation_matrix, computed once per match for all scales and peaks).
Eigen::Vector2d CentreVote(const Keypoint& k, const DatabaseFeature& d, const Eigen::Matrix2d& rotation, double s,
                           const Eigen::Vector2d& centre) {
  return Eigen::Vector2d(d.x, d.y) + s * rotation * (centre - Eigen::Vector2d(k.x, k.y));
}

bool RatioAgrees(double ratio, double scale, double tolerance) {
  return ratio > 0 && std::abs(std::log(ratio / scale)) <= std::log1p(tolerance);
}

// Vote counts per (scale hypothesis, cell): open addressing with linear probing in a table of
// twice the expected votes, grown when half full.
class VoteCounter {
 public:
  explicit VoteCounter(size_t expected) {
    size_t cap = 64;
    while (cap < 2 * expected) cap *= 2;
    slots_.assign(cap, Slot());
  }
  void Add(int h, int64_t key) {
    if (2 * (size_ + 1) > slots_.size()) Grow();
    Slot& s = Find(h, key);
    if (s.votes == 0) {
      s.h = h, s.key = key;
      ++size_;
    }
    ++s.votes;
  }
  size_t size() const { return size_; }
  template <typename F>
  void ForEach(F f) const {
    for (const Slot& s : slots_)
      if (s.votes > 0) f(s.h, s.key, s.votes);
  }

 private:
  struct Slot {
    int64_t key = 0;
    int32_t h = 0;
    int32_t votes = 0;
  };
  Slot& Find(int h, int64_t key) {
    uint64_t x = static_cast<uint64_t>(key) * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(h) * 0xC2B2AE3D27D4EB4Full;
    x ^= x >> 29;
    const size_t mask = slots_.size() - 1;
    for (size_t i = x & mask;; i = (i + 1) & mask) {
      Slot& s = slots_[i];
      if (s.votes == 0 || (s.key == key && s.h == h)) return s;
    }
  }
  void Grow() {
    std::vector<Slot> old;
    old.swap(slots_);
    slots_.assign(2 * old.size(), Slot());
    for (const Slot& s : old)
      if (s.votes > 0) Find(s.h, s.key) = s;
  }
  std::vector<Slot> slots_;
  size_t size_ = 0;
};


}  // namespace

VoteResult Localizer::Vote(const FeatureSet& query, const std::vector<MapMatch>& matches,
                           const Eigen::Vector2d& centre, VoteMap* votes,
                           const std::vector<MatchGeometry>* geometry) const {
  std::vector<MatchGeometry> computed;
  if (!geometry) {
    computed = MatchGeometries(query, matches);
    geometry = &computed;
  }
  const int ns = static_cast<int>(scales_.size());
  // One grid per scale hypothesis, all in one open-addressing table of (scale, cell) keys:
  // no allocation per vote. The counts, hence the peaks, are those of one hash map per scale.
  VoteCounter counter(matches.size() * static_cast<size_t>(std::min(ns, 4)) + 16);
  std::vector<double> log_scales(ns);
  for (int h = 0; h < ns; ++h) log_scales[h] = std::log(scales_[h]);
  const double log_tolerance = std::log1p(options_.vote.max_scale_ratio_error);
  for (size_t i = 0; i < matches.size(); ++i) {
    const Keypoint& k = query.keypoints[matches[i].query];
    const DatabaseFeature& d = db_.features[matches[i].db];
    const MatchGeometry& g = (*geometry)[i];
    if (!(g.scale_ratio > 0)) continue;
    const double log_ratio = std::log(g.scale_ratio);
    const Eigen::Matrix2d& rotation = g.rotation_matrix;
    for (int h = 0; h < ns; ++h) {
      // RatioAgrees, with its logarithm taken only near the boundary.
      const double off = std::abs(log_ratio - log_scales[h]);
      if (off > log_tolerance + 1e-9) continue;
      if (off > log_tolerance - 1e-9 && !RatioAgrees(g.scale_ratio, scales_[h], options_.vote.max_scale_ratio_error))
        continue;
      const Eigen::Vector2d c = CentreVote(k, d, rotation, scales_[h], centre);
      counter.Add(h, CellKey(CellOf(c.x(), options_.vote.cell_px), CellOf(c.y(), options_.vote.cell_px)));
    }
  }
  struct Cell {
    int votes;
    int h;
    int64_t key;
  };
  std::vector<Cell> cells;
  cells.reserve(counter.size());
  counter.ForEach([&](int h, int64_t key, int n) { cells.push_back({n, h, key}); });
  // Peaks by decreasing count; ties go to the scale nearest 1, then the cell (deterministic).
  // The walk below rarely goes past the first few hundred cells: sort those first, and the
  // rest only when it does (the same order as one full sort, the order being total).
  auto stronger = [&](const Cell& a, const Cell& b) {
    if (a.votes != b.votes) return a.votes > b.votes;
    const double da = std::abs(scales_[a.h] - 1.0), dbs = std::abs(scales_[b.h] - 1.0);
    if (da != dbs) return da < dbs;
    return a.h != b.h ? a.h < b.h : a.key < b.key;
  };
  const size_t head = std::min(cells.size(), static_cast<size_t>(64 * options_.vote.candidate_peaks + 64));
  std::partial_sort(cells.begin(), cells.begin() + head, cells.end(), stronger);
  VoteResult out;
  const int nb = options_.vote.peak_neighbourhood;
  for (size_t at = 0; at < cells.size(); ++at) {
    if (at == head) std::sort(cells.begin() + head, cells.end(), stronger);
    const Cell& c = cells[at];
    const int64_t cj = c.key >> 32;
    const int64_t ci = static_cast<int32_t>(c.key & 0xffffffffll);
    bool near = false;
    for (const VotePeak& p : out.peaks) near |= std::abs(p.i - ci) <= 2 * nb && std::abs(p.j - cj) <= 2 * nb;
    if (near) continue;
    if (!out.peaks.empty() && out.second_peak_votes == 0) out.second_peak_votes = c.votes;
    if (static_cast<int>(out.peaks.size()) < options_.vote.candidate_peaks) out.peaks.push_back({ci, cj, c.h, c.votes});
    if (static_cast<int>(out.peaks.size()) >= options_.vote.candidate_peaks && out.second_peak_votes > 0) break;
  }
  if (votes) {
    const int h = out.peaks.empty() ? unit_scale_index_ : out.peaks[0].scale_index;
    for (size_t i = 0; i < matches.size(); ++i) {
      const Keypoint& k = query.keypoints[matches[i].query];
      const DatabaseFeature& d = db_.features[matches[i].db];
      votes->centres.emplace_back(CentreVote(k, d, (*geometry)[i].rotation_matrix, scales_[h], centre).cast<float>());
    }
    if (!out.peaks.empty())
      votes->peak = Eigen::Vector2d((out.peaks[0].i + 0.5) * options_.vote.cell_px, (out.peaks[0].j + 0.5) * options_.vote.cell_px);
  }
  return out;
}

std::vector<MatchGeometry> Localizer::MatchGeometries(const FeatureSet& query,
                                                      const std::vector<MapMatch>& matches) const {
  std::vector<MatchGeometry> out;
  out.reserve(matches.size());
  for (const MapMatch& m : matches) {
    out.push_back(GeometryOf(query.keypoints[m.query], db_.features[m.db]));
    out.back().rotation_matrix = Rigid2(out.back().rotation, 0, 0).R();
  }
  return out;
}

std::vector<int> Localizer::PeakMembers(const FeatureSet& query, const std::vector<MapMatch>& matches,
                                        const VotePeak& peak, const Eigen::Vector2d& centre,
                                        const std::vector<MatchGeometry>& geometry) const {
  const int nb = options_.vote.peak_neighbourhood;
  const double s_peak = scales_[peak.scale_index];
  std::vector<int> member;
  for (size_t m = 0; m < matches.size(); ++m) {
    const Eigen::Vector2d c = CentreVote(query.keypoints[matches[m].query], db_.features[matches[m].db],
                                         geometry[m].rotation_matrix, s_peak, centre);
    if (std::abs(CellOf(c.x(), options_.vote.cell_px) - peak.i) > nb || std::abs(CellOf(c.y(), options_.vote.cell_px) - peak.j) > nb)
      continue;
    member.push_back(static_cast<int>(m));
  }
  return member;
}

int Localizer::InlierBound(const std::vector<int>& member, const std::vector<MatchGeometry>& geometry) const {
  // An inlier's rotation is within max_angle of the model's, so all lie in one window of
  // 2 max_angle on the circle: the most members any such window holds.
  const double window = 2.0 * options_.verify.max_angle_error_deg * M_PI / 180.0;
  if (window >= 2.0 * M_PI) return static_cast<int>(member.size());
  std::vector<double> a;
  a.reserve(2 * member.size());
  for (int m : member) {
    double r = std::fmod(geometry[m].rotation, 2.0 * M_PI);
    if (r < 0) r += 2.0 * M_PI;
    a.push_back(r);
  }
  std::sort(a.begin(), a.end());
  const size_t n = a.size();
  for (size_t i = 0; i < n; ++i) a.push_back(a[i] + 2.0 * M_PI);
  size_t most = 0;
  for (size_t i = 0, j = 0; i < n; ++i) {
    while (j < i + n && a[j] - a[i] <= window) ++j;
    most = std::max(most, j - i);
  }
  return static_cast<int>(most);
}

PoseHypothesis Localizer::Verify(const FeatureSet& query, const std::vector<MapMatch>& matches,
                                 const VotePeak& peak, const Eigen::Vector2d& centre, uint64_t seed,
                                 const std::vector<MatchGeometry>* geometry) const {
  std::vector<MatchGeometry> computed;
  if (!geometry) {
    computed = MatchGeometries(query, matches);
    geometry = &computed;
  }
  return VerifyMembers(query, matches, PeakMembers(query, matches, peak, centre, *geometry), centre, seed, *geometry);
}

PoseHypothesis Localizer::VerifyMembers(const FeatureSet& query, const std::vector<MapMatch>& matches,
                                        const std::vector<int>& member, const Eigen::Vector2d& centre,
                                        uint64_t seed, const std::vector<MatchGeometry>& geometry) const {
  PoseHypothesis h;
  std::vector<Eigen::Vector2d> src, dst;
  std::vector<MatchGeometry> geo;
  for (int m : member) {
    const Keypoint& k = query.keypoints[matches[m].query];
    const DatabaseFeature& d = db_.features[matches[m].db];
    src.emplace_back(k.x, k.y);
    dst.emplace_back(d.x, d.y);
    geo.push_back(geometry[m]);
  }
  if (src.size() < 2) return h;
  const double max_angle = options_.verify.max_angle_error_deg * M_PI / 180.0;
  // An inlier's orientation and SIFT scale ratio must agree with the model.
  auto agrees = [&](int i, double theta, double scale) {
    return AngleDistance(geo[i].rotation, theta) <= max_angle &&
           RatioAgrees(geo[i].scale_ratio, scale, options_.vote.max_scale_ratio_error);
  };
  RansacOptions ro;
  ro.threshold = options_.verify.ransac_threshold_px;
  ro.max_iterations = options_.verify.ransac_iterations;
  ro.min_inliers = 2;
  ro.seed = seed;
  // The scale range of the hypotheses, plus half a step each side.
  const double half_step = 0.5 * (scales_.size() > 1 ? scales_[1] - scales_[0] : options_.vote.scale_step);
  ro.min_scale = scales_.front() - half_step;
  ro.max_scale = scales_.back() + half_step;
  const RansacSim2Result rr =
      RansacSim2(src, dst, ro, [&](int i, const Sim2& model) { return agrees(i, model.theta, model.scale); });
  if (!rr.success) return h;
  Eigen::Matrix3d model = SimilarityMatrix(rr.model);
  std::vector<int> inliers = rr.inliers;
  bool perspective = false;
  const double thr2 = options_.verify.ransac_threshold_px * options_.verify.ransac_threshold_px;
  if (options_.verify.max_perspective > 0 && inliers.size() >= 8) {
    // Perspective refit: a homography on the inliers, re-collecting them twice; kept when it
    // stays a plausible tilt and explains at least as many matches.
    std::vector<int> current = inliers;
    for (int round = 0; round < 2; ++round) {
      std::vector<Eigen::Vector2d> a, b;
      for (int i : current) {
        a.push_back(src[i]);
        b.push_back(dst[i]);
      }
      bool ok = false;
      const Eigen::Matrix3d hm = FitHomography(a, b, &ok);
      if (!ok || PerspectiveChange(hm, centre) > options_.verify.max_perspective) break;
      PoseHypothesis probe;
      probe.map_from_frame = hm;
      double scale = 1;
      const Rigid2 rigid = probe.RigidAt(centre, &scale);
      if (scale < ro.min_scale || scale > ro.max_scale) break;
      std::vector<int> next;
      for (int i = 0; i < static_cast<int>(src.size()); ++i)
        if ((ApplyHomography(hm, src[i]) - dst[i]).squaredNorm() <= thr2 && agrees(i, rigid.theta, scale)) next.push_back(i);
      if (next.size() < inliers.size()) break;
      model = hm;
      inliers = next;
      perspective = true;
      current = std::move(next);
    }
  }
  // A query feature counts once, though several of its neighbours (the same ground point in
  // overlapping map images) may fit; the chance model counts its distinct positions.
  {
    std::vector<int> unique;
    std::unordered_map<int, int> seen;
    std::set<std::pair<double, double>> points;
    for (int i : inliers) {
      if (!seen.emplace(matches[member[i]].query, i).second) continue;
      unique.push_back(i);
      points.emplace(src[i].x(), src[i].y());
    }
    inliers = std::move(unique);
    h.distinct_points = static_cast<int>(points.size());
  }
  double sum2 = 0;
  for (int i : inliers) sum2 += (ApplyHomography(model, src[i]) - dst[i]).squaredNorm();
  h.ok = true;
  h.map_from_frame = model;
  h.perspective = perspective;
  h.rms_px = std::sqrt(sum2 / inliers.size());
  for (int i : inliers) h.inliers.push_back(member[i]);
  return h;
}

void Localizer::Decide(const std::vector<MapMatch>& matches, const std::vector<PoseHypothesis>& hyps,
                       const Eigen::Vector2d& centre, LocateResult* result) const {
  size_t best = 0;
  for (size_t i = 1; i < hyps.size(); ++i)
    if (hyps[i].inliers.size() > hyps[best].inliers.size()) best = i;
  if (hyps.empty() || !hyps[best].ok) {
    result->reason = result->matches < 2 ? "no matches" : "no consistent matches";
    return;
  }
  const PoseHypothesis& h = hyps[best];
  double scale = 1;
  const Rigid2 pose = h.RigidAt(centre, &scale);
  // The best competing hypothesis: another pose (its frame centre 30 px away or 1.5 deg off).
  // Distinctness weighs the evidence each explains alone: a query feature that is an inlier of
  // both (through its first and second neighbour) lies on a pattern the map holds twice and
  // speaks for neither. A query wholly on a repeat has no evidence of its own.
  auto queries_of = [&](const PoseHypothesis& x) {
    std::vector<int> q;
    for (int m : x.inliers) q.push_back(matches[m].query);
    std::sort(q.begin(), q.end());
    return q;
  };
  const std::vector<int> best_queries = queries_of(hyps[best]);
  int second = 0, own = static_cast<int>(best_queries.size()), second_own = 0;
  for (size_t i = 0; i < hyps.size(); ++i) {
    if (i == best || !hyps[i].ok) continue;
    const Rigid2 other = hyps[i].RigidAt(centre);
    const bool same = (other * centre - pose * centre).norm() < 30.0 &&
                      AngleDistance(other.theta, pose.theta) < 1.5 * M_PI / 180.0;
    if (same) continue;
    const std::vector<int> q = queries_of(hyps[i]);
    std::vector<int> shared;
    std::set_intersection(best_queries.begin(), best_queries.end(), q.begin(), q.end(), std::back_inserter(shared));
    const int best_alone = static_cast<int>(best_queries.size() - shared.size());
    const int other_alone = static_cast<int>(q.size() - shared.size());
    // The competitor that leaves the winner the least evidence of its own decides.
    if (best_alone - options_.verdict.min_own_distinctness * other_alone < own - options_.verdict.min_own_distinctness * second_own ||
        second == 0) {
      own = best_alone;
      second_own = other_alone;
      second = static_cast<int>(q.size());
    }
  }
  const int inliers = static_cast<int>(h.inliers.size());
  int repeated = 0;
  if (!db_.repeated.empty())
    for (int m : h.inliers) repeated += db_.repeated[matches[m].db] != 0;
  result->map_from_frame = pose;
  result->scale = scale;
  result->perspective = h.perspective;
  result->inliers = inliers;
  result->second_inliers = second;
  result->rms_px = h.rms_px;
  // Chance model: a wrong match's db feature lies anywhere on the map, so it falls within r of
  // where a given hypothesis puts its query feature with probability pi r^2 / area; there are
  // about area / (pi r^2) distinct positions times 2 pi / angle tolerance rotations times the
  // scale hypotheses to test.
  const double max_angle = options_.verify.max_angle_error_deg * M_PI / 180.0;
  const double r = options_.verify.ransac_threshold_px;
  const double disc = M_PI * r * r;
  const double lambda = result->matches * disc / map_area_px2_ * (max_angle / M_PI);
  const double log10_tests = std::log10(map_area_px2_ / disc) + std::log10(M_PI / max_angle) +
                             std::log10(static_cast<double>(scales_.size()));
  // Chance inliers on one query point come together (its SIFT orientations match alike), so the
  // tail counts the distinct points: 6 inliers on 2 points are no evidence.
  result->log10_nfa = log10_tests + Log10PoissonTail(lambda, h.distinct_points);
  const double nfa = std::pow(10.0, std::min(0.0, result->log10_nfa));
  result->confidence = (1.0 - nfa) * (1.0 - static_cast<double>(second) / inliers);
  if (inliers < options_.verdict.min_inliers) {
    result->reason = "too few inliers (" + std::to_string(inliers) + " < " + std::to_string(options_.verdict.min_inliers) + ")";
  } else if (h.rms_px > options_.verdict.max_rms_px) {
    result->reason = "inlier RMS too large";
  } else if (inliers - repeated < options_.verdict.min_inliers) {
    result->reason = "ambiguous: " + std::to_string(repeated) + " of " + std::to_string(inliers) +
                     " inliers lie on a pattern the map holds twice";
  } else if (second >= options_.verdict.min_inliers
                 // A competitor with a verdict-worthy support: is the winner's own evidence more
                 // than a repeat's even split?
                 ? (own < options_.verdict.min_inliers || own < options_.verdict.min_own_distinctness * second_own ||
                    Log10HalfBinomialTail(own + second_own, own) > options_.verdict.max_log10_split)
                 // A chance competitor: the winner must just outweigh it.
                 : inliers < options_.verdict.min_distinctness * second) {
    result->reason = "ambiguous: a competing pose has " + std::to_string(second) + " inliers (" +
                     std::to_string(second_own) + " of its own vs " + std::to_string(own) + ")";
  } else if (result->log10_nfa > options_.verdict.max_log10_nfa) {
    result->reason = "not significant";
  } else {
    result->localized = true;
  }
}

LocateResult Localizer::Locate(const FeatureSet& query, VoteMap* votes, cv::Size frame_size) const {
  LocateResult result;
  const auto t_start = Clock::now();
  result.features = static_cast<int>(query.size());
  if (query.size() < 2 || db_.features.empty()) {
    result.reason = query.size() < 2 ? "too few features in the query" : "empty database";
    result.timings.total = Since(t_start);
    return result;
  }
  const Eigen::Vector2d centre = FrameCentre(query, frame_size);
  auto t0 = Clock::now();
  const cv::Mat projected = Project(query);
  result.timings.projection = Since(t0);

  t0 = Clock::now();
  const std::vector<MapMatch> matches = Search(query, projected);
  result.timings.search = Since(t0);
  result.matches = static_cast<int>(matches.size());

  t0 = Clock::now();
  const std::vector<MatchGeometry> geometry = MatchGeometries(query, matches);
  const VoteResult vr = Vote(query, matches, centre, votes, &geometry);
  result.peak_votes = vr.peaks.empty() ? 0 : vr.peaks[0].votes;
  result.second_peak_votes = vr.second_peak_votes;
  result.timings.voting = Since(t0);

  t0 = Clock::now();
  Decide(matches, VerifyPeaks(query, matches, vr, centre, &geometry), centre, &result);
  result.timings.ransac = Since(t0);
  result.timings.total = Since(t_start);
  return result;
}

std::vector<PoseHypothesis> Localizer::VerifyPeaks(const FeatureSet& query, const std::vector<MapMatch>& matches,
                                                   const VoteResult& vote, const Eigen::Vector2d& centre,
                                                   const std::vector<MatchGeometry>* geometry) const {
  std::vector<PoseHypothesis> hyps;
  std::vector<MatchGeometry> computed;
  if (!geometry) {
    computed = MatchGeometries(query, matches);
    geometry = &computed;
  }
  // Early stop: once the verified hypotheses give a localized verdict, a peak whose inlier
  // bound (InlierBound) is at most 1 / early_stop_ratio of the winner's inliers cannot win
  // and, at the default ratio and verdict thresholds, passes the winner's distinctness tests as
  // a competitor; its RANSAC is skipped (an empty hypothesis stands in its place).
  int best = -1;          // the most inliers so far, as Decide picks it
  bool localized = false; // Decide's verdict on the hypotheses so far
  for (size_t p = 0; p < vote.peaks.size(); ++p) {
    const std::vector<int> member = PeakMembers(query, matches, vote.peaks[p], centre, *geometry);
    if (localized && options_.verify.early_stop_ratio * InlierBound(member, *geometry) <= hyps[best].inliers.size()) {
      hyps.emplace_back();
      hyps.back().peak = p;
      continue;
    }
    hyps.push_back(VerifyMembers(query, matches, member, centre, options_.seed + p, *geometry));
    hyps.back().peak = p;
    if (options_.verify.early_stop_ratio <= 0) continue;
    if (best < 0 || hyps.back().inliers.size() > hyps[best].inliers.size()) best = static_cast<int>(p);
    LocateResult verdict;
    verdict.matches = static_cast<int>(matches.size());
    Decide(matches, hyps, centre, &verdict);
    localized = verdict.localized;
  }
  return hyps;
}

Eigen::Vector2d Localizer::FrameCentre(const FeatureSet& query, cv::Size frame_size) const {
  int w = frame_size.width, h = frame_size.height;
  if (w <= 0 || h <= 0) {
    w = db_.frame_width;
    h = db_.frame_height;
  }
  if (w > 0 && h > 0) return Eigen::Vector2d((w - 1) * 0.5, (h - 1) * 0.5);
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const Keypoint& k : query.keypoints) {
    lo = lo.cwiseMin(Eigen::Vector2d(k.x, k.y));
    hi = hi.cwiseMax(Eigen::Vector2d(k.x, k.y));
  }
  return 0.5 * (lo + hi);
}

cv::Mat RenderVoteHeatMap(const MapDatabase& db, const VoteMap& votes, double cell_px, int min_side) {
  double x0, y0, x1, y1;
  db.Bounds(&x0, &y0, &x1, &y1);
  const double margin = std::max(db.frame_width, db.frame_height);
  x0 -= margin, y0 -= margin, x1 += margin, y1 += margin;
  const int nx = std::max(1, static_cast<int>(std::ceil((x1 - x0) / cell_px)));
  const int ny = std::max(1, static_cast<int>(std::ceil((y1 - y0) / cell_px)));
  cv::Mat counts(ny, nx, CV_32F, cv::Scalar(0));
  for (const Eigen::Vector2f& o : votes.centres) {
    const int i = static_cast<int>(std::floor((o.x() - x0) / cell_px));
    const int j = static_cast<int>(std::floor((o.y() - y0) / cell_px));
    if (i >= 0 && j >= 0 && i < nx && j < ny) counts.at<float>(j, i) += 1.0f;
  }
  cv::Mat logc;
  cv::log(counts + 1.0f, logc);
  double lo, hi;
  cv::minMaxLoc(logc, &lo, &hi);
  cv::Mat u8;
  logc.convertTo(u8, CV_8U, hi > 0 ? 255.0 / hi : 1.0);
  cv::Mat colour;
  cv::applyColorMap(u8, colour, cv::COLORMAP_JET);
  const int zoom = std::max(1, static_cast<int>(std::ceil(static_cast<double>(min_side) / std::max(nx, ny))));
  cv::Mat big;
  cv::resize(colour, big, cv::Size(nx * zoom, ny * zoom), 0, 0, cv::INTER_NEAREST);
  const cv::Point peak(static_cast<int>((votes.peak.x() - x0) / cell_px * zoom),
                       static_cast<int>((votes.peak.y() - y0) / cell_px * zoom));
  cv::circle(big, peak, std::max(6, 3 * zoom), cv::Scalar(255, 255, 255), 2);
  return big;
}

}  // namespace mgps
