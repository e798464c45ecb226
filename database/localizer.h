// Localization of a single frame in the map with no initial guess (paper, "Localization" and
// "Precise Voting"), as named steps that tests can run one at a time:
//   Project: SIFT descriptors of the query onto the database's PCA basis;
//   Search:  the `neighbours` nearest map features of each query feature in the kd-trees of
//            the scale groups its scale, times any camera-height change allowed, can reach
//            (exact, or bounded to search.leaves buckets: database/descriptor_index.h);
//   Vote:    each match proposes map_from_frame = map_from_feature_db * frame_from_feature_q^-1
//            for each hypothesised frame scale s (the camera height relative to the map's),
//            and votes for where the query's CENTRE lands, on a grid of cell_px cells per scale;
//   Verify:  the matches of each strong peak go through 2-point similarity RANSAC (x, y, theta,
//            s), refit on inliers, and, for a tilted camera, a bounded homography refit;
//   Decide:  localized only when the best hypothesis is significant (enough inliers, small
//            residual RMS under its own model, orientations and SIFT scales consistent, unlikely
//            by chance) and distinct from the best competing hypothesis. A query that fails says
//            why; it never reports a guess.
// The reported pose is rigid (what the map's poses mean): the rotation and position of the
// frame centre, with the estimated scale reported beside it (docs/database.md).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/error.h"
#include "core/features.h"
#include "core/rigid2.h"
#include "database/map_database.h"

namespace mgps {

// Each step of Localizer::Locate reads its own part of LocateOptions: Search reads `search`,
// Vote `vote`, Verify `verify` and Decide `verdict`; LocateFrame's retries of a frame that fails
// read `retry`.

// Localizer::Search: the map features each query feature is matched with.
struct LocateSearchOptions {
  // Points per leaf (bucket) of each scale group's kd-tree (database/descriptor_index.h).
  int kdtree_leaf_size = 10;
  // Leaves (buckets) the search scans per query feature and scale group, nearest first; 0 =
  // exact (every leaf that can hold a nearer feature). The exact search replaces the paper's 4
  // randomized trees with 64 checks: Debian's FLANN shuffles them with std::random_device, so
  // that two runs gave different results on up to 45 % of hard-day queries. A bound makes the
  // cost per query independent of the map's size (an exact search in 8 or 16 dimensions visits
  // a growing share of a growing map); its recall against the exact search is in
  // docs/database.md.
  int leaves = 0;
  // A bounded search over a uint8 database scans the database's own 8-bit codes in each leaf (a
  // quarter of the bytes of the floats; DescriptorIndex::UseCodes) and reports the float
  // distances of what it finds; false = the floats. No effect on the exact search.
  bool codes = true;
  // Map features matched to each query feature, nearest first (paper: 1). With 2, a ground
  // pattern that the map holds twice gives both copies the same support, so the verdict's
  // distinctness test sees the repeat; the nearest neighbour in few PCA dimensions is often
  // not the true one, and the second brings it back. 8 recover far more on degraded queries
  // (motion blur, defocus, noise: 52 -> 82 % of a hard day on tiles, docs/evaluation.md) for
  // about 2 ms of voting and RANSAC per query; the chance model scales with the match count.
  int neighbours = 8;
  // Also search the neighbouring scale group when the query scale is within this relative
  // distance of a group cut (0 = only the feature's own group, as the paper; 0.15 finds ~15%
  // more true matches on feature-poor ground, measured in docs/database.md). The allowed
  // camera-height change (LocateVoteOptions::max_scale_change) widens it further.
  double scale_margin = 0.15;
};

// Localizer::Vote: the votes of the matches for the frame centre, and their peaks.
struct LocateVoteOptions {
  // Largest relative change of the frame scale (camera height) from the map's: hypotheses
  // cover [1 - max_scale_change, 1 + max_scale_change] (0 = the paper's rigid model).
  double max_scale_change = 0.10;
  // Spacing of the scale hypotheses of the voting (relative).
  double scale_step = 0.025;
  // A match votes only for scales within this relative distance of its own SIFT scale ratio
  // (map feature scale / query feature scale), and an inlier's ratio must agree with the
  // model's scale as well.
  double max_scale_ratio_error = 0.4;
  // Voting grid cell, map px (paper: 50); Check() wants [1, 1e6].
  double cell_px = 50.0;
  // Distinct vote peaks verified by RANSAC; the best verified one wins (8 neighbours give more
  // chance peaks, so the true one may rank lower).
  int candidate_peaks = 8;
  // Cells around a peak whose matches go to RANSAC (1 = the 3 x 3 block: origins on a cell
  // border split their votes).
  int peak_neighbourhood = 1;
};

// Localizer::Verify: RANSAC on the matches of each peak.
struct LocateVerifyOptions {
  // RANSAC inlier threshold, px (paper: 5).
  double ransac_threshold_px = 5.0;
  // RANSAC hypotheses (paper: 1000).
  int ransac_iterations = 1000;
  // Inliers must also agree in feature orientation with the fitted rotation, degrees.
  double max_angle_error_deg = 20.0;
  // Perspective refit: a homography on the similarity's inliers, kept when it explains at least
  // as many matches; its perspective may change the scale by at most this fraction between the
  // frame centre and a corner (a 2.5 deg tilt of a 1280x1024 camera at the paper's height is
  // 0.022). 0 = similarity only.
  double max_perspective = 0.05;
  // Early stop: once the peaks verified so far give a localized verdict, a later peak whose
  // inlier bound (InlierBound: its matches with rotations in one window of the angle tolerance)
  // is at most 1/early_stop_ratio of the winner's inliers is not verified. Such a peak cannot
  // win, and at 5 with the verdict's thresholds at their defaults, as a competitor it
  // passes the winner's distinctness tests; second_inliers and confidence may change where it
  // would have been the strongest competitor (then often 0, and confidence 1). 0 = verify every
  // peak: the default, since RANSAC takes well under a millisecond (the bench set: 0.58 ->
  // 0.43 ms per query at 5) and the competitor's figures are worth more.
  double early_stop_ratio = 0.0;
};

// Localizer::Decide: the verdict on the best verified pose.
struct LocateVerdictOptions {
  // Verdict: at least this many inliers.
  int min_inliers = 6;
  // Verdict: inlier RMS residual of the fitted model at most this, px. Chance inliers spread over
  // the r = 5 px disc have RMS r / sqrt 2 = 3.5 px, so 3.5 would pass them; true ones are 0.3-2 px
  // (of 9,742 correct hard-day poses 2 were above 2.5; a 6-inlier chance pose on wood had 2.8).
  double max_rms_px = 2.5;
  // Verdict against a chance competitor (fewer than min_inliers): the winner's inliers at least
  // this multiple of the best competing (other) pose's.
  double min_distinctness = 2.0;
  // Verdict against a supported competitor (a pattern the map may hold twice): the inliers only
  // the winner explains at least min_inliers and this multiple of those only the competitor
  // explains ...
  double min_own_distinctness = 1.5;
  // ... and so lopsided that a ground repeated in the map (which splits the evidence evenly
  // between its copies) gives such a split with log10 probability at most this (binomial, 1/2).
  double max_log10_split = -2.0;
  // Verdict: log10 of the expected number of chance hypotheses this good at most this.
  double max_log10_nfa = -6.0;
};

// LocateFrame: the retries of a frame that is not localized.
struct LocateRetryOptions {
  // Blurred frames: a frame that is not localized is deconvolved (core/deblur.h) for a motion
  // blur of deblur_px px along each of deblur_directions directions in turn (spaced evenly over
  // 180 deg from the direction of its weakest gradients), and located again until one
  // localizes; each retry's chance count includes all the attempts (log10 NFA + log10 of the
  // attempts). The length need not be right: 8 px recovers about as many frames of a hard day
  // with 3-11 px of blur as the true length and direction of each frame (docs/evaluation.md).
  // 0 = off. Costs time only on frames that fail.
  double deblur_px = 8.0;
  int deblur_directions = 4;
  // A frame that no deblur_px attempt localizes is tried along the same directions for a blur
  // this long (the longest blurs of a hard day leave too few keypoints after an 8 px
  // deconvolution); the chance count then includes both rounds. Hard day, 8 dims: tiles 96.0 ->
  // 97.0 %, wood 96.0 -> 97.5 %, concrete 99.0 -> 99.5 %, asphalt photo 99.0 -> 100 %, no wrong
  // verdict (docs/evaluation.md). 0 = off.
  double deblur_long_px = 11.0;
  // Wiener noise-to-signal ratio of the deconvolution.
  double deblur_nsr = 0.05;
  // The soft rounds: a frame that those rounds do not localize is tried again for both lengths
  // with this gentler noise-to-signal ratio along soft_directions directions (0, or soft_nsr =
  // deblur_nsr: not). The sharper deconvolution suits the real asphalt photo (its frames
  // recovered with 48-54 inliers at 0.05, 5-16 at 0.15), the gentler one the synthetic tiles and
  // wood (3-4 inliers at 0.05, 8-19 at 0.15): at 0.15 along 8 directions, hard day at 8 dims,
  // tiles 97.0 -> 99.5 %, wood 97.5 -> 99.0 %, the seven other grounds the same, no wrong verdict
  // (docs/evaluation.md). Over queries off the searched map (a sharded search near a prior)
  // their 16 more attempts gave a chance pose of 6 inliers on 2 distinct points (the
  // orientations of one keypoint share its position), which the chance model refuses since it
  // counts distinct points (PoseHypothesis::distinct_points). Costs only frames that fail every
  // round before it.
  double soft_nsr = 0.15;
  int soft_directions = 8;
  // Where the map's SIFT caps the keypoints (the map's sift.max_features), a frame that fails is
  // extracted again keeping up to this many (a frame with fewer at the contrast threshold is
  // filled to as many at the lowest threshold, the adaptive rule triggered at this count),
  // located again as it is, and the deblur retries keep as many (the chance count includes
  // this attempt). Only frames that fail pay for it.
  // 0 or at most the map's sift.max_features = the map's cap.
  int max_features = 1200;
};

// One round of the deconvolution retries: a motion blur of length_px along `directions`
// directions spaced evenly over 180 deg, Wiener noise-to-signal ratio nsr.
struct DeblurRound {
  double length_px = 0;
  double nsr = 0;
  int directions = 0;
};

// The rounds LocateFrame tries on a frame that fails, in order: deblur_px, then deblur_long_px
// (when > 0), at deblur_nsr along deblur_directions; then, with soft_nsr, the same lengths at
// soft_nsr along soft_directions. None when deblur_px or deblur_directions is 0.
std::vector<DeblurRound> DeblurRounds(const LocateRetryOptions& options);

struct LocateOptions {
  LocateSearchOptions search;
  LocateVoteOptions vote;
  LocateVerifyOptions verify;
  LocateVerdictOptions verdict;
  LocateRetryOptions retry;
  // Seed of RANSAC (deterministic results).
  uint64_t seed = 7;
  // SIFT of the query (must match the database's settings).
  SiftOptions sift;
  // A query keeps more keypoints than a map image where the adaptive contrast rule of sift
  // (SiftOptions::min_features_per_mpx) triggers: the map holds a sample of a few dozen features
  // per image anyway, and every further query keypoint is one more chance to meet one of them
  // (a blurred, dim or partly covered query on smooth ground keeps too few at the map's fill).
  // On a query the rule fills to the larger of sift.adaptive_fill and query_adaptive_fill and
  // goes down to the smaller of sift.min_contrast_threshold and query_min_contrast_threshold;
  // the trigger is the map's, so a query above it is extracted exactly as a map image is.
  // Hard day, 8 dims (docs/evaluation.md): tiles 93.0 -> 96.0 %, wood 93.5 -> 96.0 %, concrete
  // 98.0 -> 99.0 %, asphalt photo 97.0 -> 99.0 %, no wrong verdict. 0 = the map's values.
  double query_adaptive_fill = 6.0;
  double query_min_contrast_threshold = 0.005;

  bool Check() const;
  // sift with the query overrides above: the settings a query is extracted with.
  SiftOptions QuerySift() const;
};

// Seconds spent in each step of one query.
struct LocateTimings {
  double features = 0;    // image read + SIFT (+ undistortion)
  double projection = 0;  // PCA projection
  double search = 0;      // nearest map features
  double voting = 0;      // votes and peaks
  double ransac = 0;      // RANSAC, refit and verdict
  double total = 0;

  // Adds every step of another attempt at the same frame.
  LocateTimings& operator+=(const LocateTimings& o) {
    features += o.features, projection += o.projection, search += o.search;
    voting += o.voting, ransac += o.ransac, total += o.total;
    return *this;
  }
};

// The steps of LocateTimings in order (total last), for sums and means over queries.
inline constexpr double LocateTimings::*kLocateSteps[] = {&LocateTimings::features, &LocateTimings::projection,
                                                          &LocateTimings::search,   &LocateTimings::voting,
                                                          &LocateTimings::ransac,   &LocateTimings::total};

struct LocateResult {
  bool localized = false;
  // Why the verdict is "not localized" (empty when localized).
  std::string reason;
  // The best hypothesis (meaningful only when localized; never report it otherwise).
  Rigid2 map_from_frame;
  int features = 0;
  int matches = 0;
  int peak_votes = 0;
  int second_peak_votes = 0;
  int inliers = 0;
  // Inliers of the best competing (different pose) hypothesis.
  int second_inliers = 0;
  // Estimated frame scale relative to the map (camera height / map camera height), 1 = same.
  double scale = 1.0;
  // The perspective refit explained the matches better than the similarity.
  bool perspective = false;
  // The direction of the motion blur removed before the pose was found (degrees in [0, 180),
  // image x right, y down); negative when the frame was used as it is.
  double deblur_deg = -1;
  double rms_px = 0;
  double log10_nfa = 0;
  // In [0, 1]: (1 - min(1, NFA)) * (1 - second_inliers / inliers).
  double confidence = 0;
  LocateTimings timings;
};

// The votes of one query, for heat maps (paper Fig. 6): where each match puts the frame centre
// at the winning scale hypothesis.
struct VoteMap {
  std::vector<Eigen::Vector2f> centres;
  // Cell of the winning peak's centre, map px.
  Eigen::Vector2d peak = Eigen::Vector2d::Zero();
};

// A query feature and one of its nearest map features.
struct MapMatch {
  int query = 0;
  int db = 0;
  // Squared L2 distance of the projected descriptors.
  float distance = 0;
};

// A cell of the voting grid (scale hypothesis `scale_index`) that drew many votes.
struct VotePeak {
  int64_t i = 0, j = 0;
  int scale_index = 0;
  int votes = 0;
};

// What a match implies for the pose: the map_from_frame rotation (radians, and as a matrix) and
// the ratio of its feature scales (map / query). Computed once per match for all the peaks.
struct MatchGeometry {
  double rotation = 0;
  double scale_ratio = 0;
  Eigen::Matrix2d rotation_matrix = Eigen::Matrix2d::Identity();
};

struct VoteResult {
  // Distinct peaks (no two within 2 * peak_neighbourhood cells), strongest first.
  std::vector<VotePeak> peaks;
  // Votes of the strongest cell away from the first peak.
  int second_peak_votes = 0;
};

// A verified pose: map_from_frame as a homography (a similarity unless the perspective refit
// won), with the matches it explains.
struct PoseHypothesis {
  bool ok = false;
  Eigen::Matrix3d map_from_frame = Eigen::Matrix3d::Identity();
  bool perspective = false;
  // Indices into the match list.
  std::vector<int> inliers;
  // The distinct query positions among them: the orientations SIFT gives one keypoint share its
  // position, and its copies match alike, so the chance model counts these, not the inliers.
  int distinct_points = 0;
  double rms_px = 0;
  // Index of the peak it came from.
  size_t peak = 0;
  // The rigid pose and scale at the frame centre c: map_from_frame(c) = rigid(c), the rigid
  // rotation that of the homography's Jacobian at c.
  Rigid2 RigidAt(const Eigen::Vector2d& centre, double* scale = nullptr) const;
};

// LocateImage's error for an image that decodes (or declares its size) but cannot be a query
// of this map: QueryImageProblem's reasons.
class QueryImageError : public FileError {
 public:
  using FileError::FileError;
};

class Localizer {
 public:
  // Builds one kd-tree per scale group (deterministic: it depends only on the data). Keeps a
  // reference to db, which must outlive the localizer. The chance model of the verdict uses
  // searched_area_m2 as the ground a chance match may land on (a part of a larger map: the
  // tiles searched, shards.h); 0 = db's covered area (CoveredAreaM2).
  Localizer(const MapDatabase& db, const LocateOptions& options, double searched_area_m2 = 0);
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  // Localizes query features (ideal pixels) of a frame of the given size (empty: the map's
  // frame size, or the keypoints' extent when unknown). Thread-safe. votes, when given, gets
  // the votes.
  LocateResult Locate(const FeatureSet& query, VoteMap* votes = nullptr,
                      cv::Size frame_size = cv::Size()) const;
  // Reads the image, extracts SIFT (undistorting with camera when given) and localizes.
  // Throws FileError naming the file for an unreadable image, QueryImageError for one
  // QueryImageProblem refuses (a huge one before decoding it where its header tells the size).
  LocateResult LocateImage(const std::string& path, const CameraModel* camera,
                           VoteMap* votes = nullptr) const;
  // A query may have at most kMaxQueryAreaFactor times the pixels of its expected frame size
  // (the camera's when given, else the map's), or kMaxQueryPixelsUnknownFrame when neither is
  // known (a Micro-GPS database of version 1).
  static constexpr int64_t kMaxQueryAreaFactor = 4;
  static constexpr int64_t kMaxQueryPixelsUnknownFrame = int64_t(1) << 28;
  int64_t MaxQueryPixels(const CameraModel* camera) const;
  // Why a width x height query cannot be localized ("" when it can): more pixels than
  // MaxQueryPixels; another size than the camera's (when given) or the map's frames (when the
  // database knows it); too small for SIFT.
  std::string QueryImageProblem(int width, int height, const CameraModel* camera) const;
  // The query image as LocateImage reads it, with the same checks and errors.
  cv::Mat ReadQueryImage(const std::string& path, const CameraModel* camera) const;
  // The same for an image in memory (8- or 16-bit gray), with the blurred-frame retries of
  // deblur_px; timings.features is SIFT, undistortion and deconvolution only. `features`: the
  // image's features when the caller has them (QueryFeatures of gray; not extracted again).
  LocateResult LocateFrame(const cv::Mat& gray, const CameraModel* camera, VoteMap* votes = nullptr,
                           const FeatureSet* features = nullptr) const;

  // The steps of Locate, each usable alone (see the file comment).
  cv::Mat Project(const FeatureSet& query) const;
  std::vector<MapMatch> Search(const FeatureSet& query, const cv::Mat& projected) const;
  // Votes for the frame centre `centre` (query px) at every scale hypothesis.
  // geometry, here and in Verify and VerifyPeaks: MatchGeometries of the matches, when the
  // caller has them (else computed).
  VoteResult Vote(const FeatureSet& query, const std::vector<MapMatch>& matches,
                  const Eigen::Vector2d& centre, VoteMap* votes = nullptr,
                  const std::vector<MatchGeometry>* geometry = nullptr) const;
  PoseHypothesis Verify(const FeatureSet& query, const std::vector<MapMatch>& matches,
                        const VotePeak& peak, const Eigen::Vector2d& centre, uint64_t seed,
                        const std::vector<MatchGeometry>* geometry = nullptr) const;
  // The matches (indices) whose vote at the peak's scale lands in the peak's neighbourhood
  // (peak_neighbourhood): those Verify fits.
  std::vector<int> PeakMembers(const FeatureSet& query, const std::vector<MapMatch>& matches, const VotePeak& peak,
                               const Eigen::Vector2d& centre, const std::vector<MatchGeometry>& geometry) const;
  // An upper bound on the inliers Verify can find among these members: the most whose
  // rotations fit in one window of 2 max_angle_error_deg (an inlier agrees with the model's).
  int InlierBound(const std::vector<int>& member, const std::vector<MatchGeometry>& geometry) const;
  // Verify on the given members.
  PoseHypothesis VerifyMembers(const FeatureSet& query, const std::vector<MapMatch>& matches,
                               const std::vector<int>& member, const Eigen::Vector2d& centre, uint64_t seed,
                               const std::vector<MatchGeometry>& geometry) const;
  // The geometry of each match.
  std::vector<MatchGeometry> MatchGeometries(const FeatureSet& query, const std::vector<MapMatch>& matches) const;
  // Fills the verdict fields of result from the hypotheses (one per peak). Inliers on features
  // the database flags repeated (repeats.h) are no evidence: a winner left with fewer than
  // min_inliers others is "ambiguous".
  void Decide(const std::vector<MapMatch>& matches, const std::vector<PoseHypothesis>& hypotheses,
              const Eigen::Vector2d& centre, LocateResult* result) const;
  // Verify for each peak of a Vote, seeded by the peak's rank (the hypotheses Decide judges).
  std::vector<PoseHypothesis> VerifyPeaks(const FeatureSet& query, const std::vector<MapMatch>& matches,
                                          const VoteResult& vote, const Eigen::Vector2d& centre,
                                          const std::vector<MatchGeometry>* geometry = nullptr) const;
  // The frame centre in query px for a frame of frame_size (empty: the map's frame size, or
  // the middle of the keypoints' extent when unknown).
  Eigen::Vector2d FrameCentre(const FeatureSet& query, cv::Size frame_size) const;

  // The frame scales the voting hypothesises.
  const std::vector<double>& scale_hypotheses() const { return scales_; }
  const MapDatabase& database() const { return db_; }
  const LocateOptions& options() const { return options_; }
  // Seconds spent building the indices.
  double index_seconds() const { return index_seconds_; }
  // The ground area the chance model assumes, map px^2.
  double searched_area_px2() const { return map_area_px2_; }

 private:
  struct Index;
  const MapDatabase& db_;
  LocateOptions options_;
  std::vector<std::unique_ptr<Index>> groups_;
  std::vector<double> scales_;
  int unit_scale_index_ = 0;
  double map_area_px2_ = 1.0;
  double index_seconds_ = 0.0;
};

// The SIFT features of a query image, in ideal pixels when a camera with distortion is given;
// with a region, of that part of the image only (keypoints still in the image's pixels).
FeatureSet QueryFeatures(const cv::Mat& image, const SiftOptions& sift, const CameraModel* camera,
                         const cv::Rect& region = cv::Rect());

// A voting heat map over the map's extent (log-scaled counts, JET colours, the peak circled),
// CV_8UC3, at least min_side px on its longer side.
cv::Mat RenderVoteHeatMap(const MapDatabase& db, const VoteMap& votes, double cell_px,
                          int min_side = 600);

}  // namespace mgps
