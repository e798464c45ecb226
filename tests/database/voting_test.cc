// Precise voting and RANSAC on a synthetic map database built in memory (no images): the
// localizer recovers a known pose, and a strong but geometrically inconsistent vote peak is
// rejected instead of being reported as a pose.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "database/localizer.h"
#include "database/map_database.h"
#include "database/pca.h"

namespace mgps {
namespace {

constexpr int kDim = 128;

cv::Mat RandomUnitRows(int n, std::mt19937_64* rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);
  cv::Mat m(n, kDim, CV_32F);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < kDim; ++c) m.at<float>(r, c) = normal(*rng);
    cv::normalize(m.row(r), m.row(r));
  }
  return m;
}

// A 2 m x 2 m map (px at 0.16 mm) of random features with random descriptors.
struct SyntheticMap {
  MapDatabase db;
  cv::Mat full;  // the 128-d descriptors before projection
};

// repeat_from / repeat_size / repeat_shift (px): the features inside that block are copied,
// descriptors and all, to the block shifted by repeat_shift (whose own features are removed), a
// ground pattern the map holds twice.
SyntheticMap MakeMap(int n, uint64_t seed, const Eigen::Vector2d& repeat_from = Eigen::Vector2d::Zero(),
                     const Eigen::Vector2d& repeat_size = Eigen::Vector2d::Zero(),
                     const Eigen::Vector2d& repeat_shift = Eigen::Vector2d::Zero()) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(0.0, 2000.0 / 0.16), ang(-M_PI, M_PI), scale(4.0, 40.0);
  SyntheticMap m;
  m.full = RandomUnitRows(n, &rng);
  std::vector<DatabaseSource> sources(1);
  sources[0].path = "map";
  std::vector<Keypoint> kps(n);
  for (Keypoint& k : kps) {
    k.x = static_cast<float>(pos(rng));
    k.y = static_cast<float>(pos(rng));
    k.angle = static_cast<float>(ang(rng));
    k.scale = static_cast<float>(scale(rng));
  }
  const PcaBasis basis = TrainPca(m.full.rowRange(0, 4000), 32);
  if (repeat_size.x() > 0) {
    auto inside = [&](const Keypoint& k, const Eigen::Vector2d& at) {
      return k.x >= at.x() && k.y >= at.y() && k.x < at.x() + repeat_size.x() && k.y < at.y() + repeat_size.y();
    };
    std::vector<Keypoint> kept, copies;
    cv::Mat kept_rows, copy_rows;
    for (int i = 0; i < n; ++i) {
      if (inside(kps[i], repeat_from + repeat_shift)) continue;
      kept.push_back(kps[i]);
      kept_rows.push_back(m.full.row(i));
      if (inside(kps[i], repeat_from)) {
        Keypoint c = kps[i];
        c.x += static_cast<float>(repeat_shift.x());
        c.y += static_cast<float>(repeat_shift.y());
        copies.push_back(c);
        copy_rows.push_back(m.full.row(i));
      }
    }
    kept.insert(kept.end(), copies.begin(), copies.end());
    kept_rows.push_back(copy_rows);
    kps = kept;
    m.full = kept_rows;
    n = static_cast<int>(kps.size());
  }
  BuildDbOptions o;
  o.features_per_image = n;
  o.dims = 16;
  o.threads = 1;
  FeatureSet f;
  f.keypoints = kps;
  f.descriptors = m.full;
  m.db = BuildMapDatabase(sources, [&](size_t) { return f; }, basis, o);
  m.db.frame_width = 640;
  m.db.frame_height = 512;
  return m;
}

// Query features: db features seen from map_from_frame (with pixel noise), plus clutter.
FeatureSet MakeQuery(const SyntheticMap& m, const Rigid2& map_from_frame, int inliers, int clutter,
                     uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.3);
  FeatureSet q;
  q.descriptors = cv::Mat(0, kDim, CV_32F);
  const Rigid2 frame_from_map = map_from_frame.Inverse();
  int taken = 0;
  for (size_t i = 0; i < m.db.features.size() && taken < inliers; ++i) {
    const DatabaseFeature& d = m.db.features[i];
    const Eigen::Vector2d p = frame_from_map * Eigen::Vector2d(d.x, d.y);
    if (p.x() < 0 || p.y() < 0 || p.x() > 639 || p.y() > 511) continue;
    Keypoint k;
    k.x = static_cast<float>(p.x() + noise(rng));
    k.y = static_cast<float>(p.y() + noise(rng));
    k.angle = static_cast<float>(WrapAngle(d.angle - map_from_frame.theta + 0.02 * noise(rng)));
    k.scale = d.scale;
    q.keypoints.push_back(k);
    // The full descriptor of this feature, found by its projection (rows were reordered).
    cv::Mat row = m.db.descriptors.row(static_cast<int>(i));
    cv::Mat back;
    cv::gemm(row, m.db.basis.components, 1.0, m.db.basis.mean, 1.0, back);  // approx. inverse
    q.descriptors.push_back(back);
    ++taken;
  }
  cv::Mat extra = RandomUnitRows(clutter, &rng);
  std::uniform_real_distribution<double> px(0, 639), py(0, 511), ang(-M_PI, M_PI), scale(4.0, 40.0);
  for (int i = 0; i < clutter; ++i) {
    Keypoint k;
    k.x = static_cast<float>(px(rng));
    k.y = static_cast<float>(py(rng));
    k.angle = static_cast<float>(ang(rng));
    k.scale = static_cast<float>(scale(rng));
    q.keypoints.push_back(k);
    q.descriptors.push_back(extra.row(i));
  }
  return q;
}

TEST(Voting, RecoversAKnownPose) {
  // Dense enough that a 640 x 512 frame holds ~60 map features (as 50 per map image do).
  const SyntheticMap m = MakeMap(27000, 3);
  const Localizer localizer(m.db, LocateOptions());
  const Rigid2 truth(0.7, 9000.0, 7000.0);
  const FeatureSet q = MakeQuery(m, truth, 30, 600, 5);
  VoteMap votes;
  const LocateResult r = localizer.Locate(q, &votes);
  ASSERT_TRUE(r.localized) << r.reason;
  EXPECT_NEAR(r.map_from_frame.t.x(), truth.t.x(), 1.0);
  EXPECT_NEAR(r.map_from_frame.t.y(), truth.t.y(), 1.0);
  EXPECT_NEAR(AngleDistance(r.map_from_frame.theta, truth.theta), 0.0, 0.01);
  EXPECT_GE(r.inliers, 25);
  // The votes split over the cells near the true centre, and the peak's neighbourhood still
  // brings them all to RANSAC.
  EXPECT_GE(r.peak_votes, 8);
  EXPECT_NEAR(r.scale, 1.0, 0.002);
  EXPECT_LT(r.second_peak_votes, 10);
  EXPECT_GT(r.confidence, 0.5);
  EXPECT_EQ(votes.centres.size(), static_cast<size_t>(r.matches));
  const Eigen::Vector2d centre(639 * 0.5, 511 * 0.5);
  EXPECT_LT((votes.peak - truth * centre).norm(), 2 * 50.0);
  const cv::Mat heat = RenderVoteHeatMap(m.db, votes, 50.0);
  EXPECT_EQ(heat.type(), CV_8UC3);
  EXPECT_GE(std::max(heat.cols, heat.rows), 600);
}

// Appends matches that all vote for the frame centre at `centre_in_map` but with random
// rotations: a strong vote peak that no single rigid motion explains.
void AddFalsePeak(const SyntheticMap& m, const Eigen::Vector2d& centre_in_map, int count, uint64_t seed,
                  MapDatabase* db, FeatureSet* q) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> px(0, 639), py(0, 511), ang(-M_PI, M_PI), jitter(-8, 8);
  for (int i = 0; i < count; ++i) {
    Keypoint k;
    k.x = static_cast<float>(px(rng));
    k.y = static_cast<float>(py(rng));
    k.angle = static_cast<float>(ang(rng));
    k.scale = 10.0f;
    const double phi = ang(rng);
    Rigid2 fake(phi, Eigen::Vector2d::Zero());
    fake.t = centre_in_map + Eigen::Vector2d(jitter(rng), jitter(rng)) - fake.R() * Eigen::Vector2d(319.5, 255.5);
    const Eigen::Vector2d p = fake * Eigen::Vector2d(k.x, k.y);
    DatabaseFeature d;
    d.x = static_cast<float>(p.x());
    d.y = static_cast<float>(p.y());
    d.angle = static_cast<float>(WrapAngle(phi + k.angle));
    d.scale = 10.0f;
    // The query descriptor is exactly the stored one (a perfect but wrong match).
    cv::Mat row = RandomUnitRows(1, &rng);
    cv::Mat proj = m.db.basis.Project(row, m.db.dims);
    const int g = db->GroupOfScale(d.scale);
    const int at = static_cast<int>(db->group_begin[g + 1]);
    db->features.insert(db->features.begin() + at, d);
    cv::Mat desc;
    desc.push_back(db->descriptors.rowRange(0, at));
    desc.push_back(proj);
    if (at < db->descriptors.rows) desc.push_back(db->descriptors.rowRange(at, db->descriptors.rows));
    db->descriptors = desc;
    for (int h = g + 1; h < static_cast<int>(db->group_begin.size()); ++h) ++db->group_begin[h];
    q->keypoints.push_back(k);
    q->descriptors.push_back(row);
  }
}

TEST(Voting, TheSearchIsExactAndTheSameInEveryLocalizer) {
  // Two localizers over one map find the same neighbours, and they are the exact nearest ones
  // (FLANN's randomized trees were shuffled by std::random_device: different in every run).
  const SyntheticMap m = MakeMap(20000, 11);
  const FeatureSet q = MakeQuery(m, Rigid2(0.2, 5000.0, 4000.0), 30, 300, 3);
  LocateOptions o;
  o.search.neighbours = 8;
  o.vote.max_scale_change = 0;  // one scale group per query feature: comparable with brute force
  o.search.scale_margin = 0;
  const Localizer a(m.db, o), b(m.db, o);
  const cv::Mat pa = a.Project(q);
  const std::vector<MapMatch> ma = a.Search(q, pa), mb = b.Search(q, b.Project(q));
  ASSERT_EQ(ma.size(), mb.size());
  for (size_t i = 0; i < ma.size(); ++i) {
    EXPECT_EQ(ma[i].query, mb[i].query);
    EXPECT_EQ(ma[i].db, mb[i].db);
    EXPECT_EQ(ma[i].distance, mb[i].distance);
  }
  // Brute force over the feature's scale group: the same 8 nearest distances.
  size_t checked = 0;
  for (int i = 0; i < static_cast<int>(q.size()) && checked < 40; ++i, ++checked) {
    const int g = m.db.GroupOfScale(q.keypoints[i].scale);
    std::vector<float> d;
    for (uint32_t j = m.db.group_begin[g]; j < m.db.group_begin[g + 1]; ++j) {
      const cv::Mat diff = pa.row(i) - m.db.descriptors.row(static_cast<int>(j));
      d.push_back(static_cast<float>(diff.dot(diff)));
    }
    std::sort(d.begin(), d.end());
    std::vector<float> found;
    for (const MapMatch& mm : ma)
      if (mm.query == i) found.push_back(mm.distance);
    ASSERT_EQ(found.size(), 8u);
    for (size_t r = 0; r < 8; ++r) EXPECT_NEAR(found[r], d[r], 1e-4f * (1 + d[r]));
  }
}

TEST(Voting, RansacRejectsAWrongPeak) {
  SyntheticMap m = MakeMap(27000, 4);
  const Rigid2 truth(-2.0, 5000.0, 9000.0);
  FeatureSet q = MakeQuery(m, truth, 20, 400, 6);
  MapDatabase db = m.db;
  AddFalsePeak(m, Eigen::Vector2d(10025.0, 3025.0), 45, 8, &db, &q);
  {
    // Only the (false) strongest peak is verified: it must not become a pose.
    LocateOptions o;
    o.vote.candidate_peaks = 1;
    const Localizer localizer(db, o);
    const LocateResult r = localizer.Locate(q);
    EXPECT_GE(r.peak_votes, 40);
    EXPECT_FALSE(r.localized) << "claimed " << r.map_from_frame.t.transpose();
    EXPECT_FALSE(r.reason.empty());
  }
  {
    // With several candidate peaks the true one wins RANSAC although it has fewer votes.
    const Localizer localizer(db, LocateOptions());
    const LocateResult r = localizer.Locate(q);
    ASSERT_TRUE(r.localized) << r.reason;
    EXPECT_LT((r.map_from_frame.t - truth.t).norm(), 1.0);
  }
}

// Early stop: every peak's inliers are within its InlierBound; with early_stop_ratio 5 the
// localized winner skips the clutter peaks whose bound is at most a fifth of its inliers, and
// the verdict and pose are those of verifying every peak.
TEST(Voting, EarlyStopSkipsOnlyPeaksThatCannotWin) {
  const SyntheticMap m = MakeMap(27000, 3);
  const Rigid2 truth(0.7, 9000.0, 7000.0);
  const FeatureSet q = MakeQuery(m, truth, 30, 600, 5);
  LocateOptions all;
  all.verify.early_stop_ratio = 0;
  LocateOptions early;
  early.verify.early_stop_ratio = 5;
  const Localizer every(m.db, all), stopping(m.db, early);
  const Eigen::Vector2d centre = every.FrameCentre(q, cv::Size(640, 512));
  const std::vector<MapMatch> matches = every.Search(q, every.Project(q));
  const std::vector<MatchGeometry> geometry = every.MatchGeometries(q, matches);
  const VoteResult vote = every.Vote(q, matches, centre, nullptr, &geometry);
  ASSERT_GE(vote.peaks.size(), 4u);
  const std::vector<PoseHypothesis> a = every.VerifyPeaks(q, matches, vote, centre, &geometry);
  const std::vector<PoseHypothesis> b = stopping.VerifyPeaks(q, matches, vote, centre, &geometry);
  ASSERT_EQ(a.size(), vote.peaks.size());
  ASSERT_EQ(b.size(), a.size());
  size_t best = 0;
  for (size_t p = 0; p < a.size(); ++p) {
    const int bound = every.InlierBound(every.PeakMembers(q, matches, vote.peaks[p], centre, geometry), geometry);
    EXPECT_LE(static_cast<int>(a[p].inliers.size()), bound) << "peak " << p;
    if (a[p].inliers.size() > a[best].inliers.size()) best = p;
  }
  ASSERT_GE(a[best].inliers.size(), 25u);
  int skipped = 0;
  for (size_t p = 0; p < a.size(); ++p) {
    EXPECT_EQ(b[p].peak, p);
    if (b[p].ok) {
      // A verified peak is verified alike (same members, same seed).
      EXPECT_EQ(b[p].inliers, a[p].inliers) << "peak " << p;
      continue;
    }
    if (!a[p].ok) continue;
    ++skipped;
    EXPECT_GT(p, best);
    const int bound = every.InlierBound(every.PeakMembers(q, matches, vote.peaks[p], centre, geometry), geometry);
    EXPECT_LE(5 * bound, static_cast<int>(a[best].inliers.size())) << "peak " << p;
  }
  EXPECT_GE(skipped, 1);
  const LocateResult ra = every.Locate(q), rb = stopping.Locate(q);
  ASSERT_TRUE(ra.localized) << ra.reason;
  ASSERT_TRUE(rb.localized) << rb.reason;
  EXPECT_EQ(rb.inliers, ra.inliers);
  EXPECT_EQ(rb.map_from_frame.t, ra.map_from_frame.t);
  EXPECT_EQ(rb.map_from_frame.theta, ra.map_from_frame.theta);
}

// InlierBound counts the members in the fullest window of twice the angle tolerance, across
// the wrap at +-180 deg.
TEST(Voting, InlierBoundWrapsAround) {
  const SyntheticMap m = MakeMap(5000, 3);
  LocateOptions o;
  o.verify.max_angle_error_deg = 20;
  const Localizer localizer(m.db, o);
  std::vector<MatchGeometry> g(6);
  const double deg = M_PI / 180.0;
  const double rotations[] = {179 * deg, -170 * deg, -150 * deg, 0.0, 30 * deg, 100 * deg};
  for (int i = 0; i < 6; ++i) g[i].rotation = rotations[i];
  // 179, -170 and -150 deg lie within 31 deg of each other across the wrap.
  EXPECT_EQ(localizer.InlierBound({0, 1, 2, 3, 4, 5}, g), 3);
  EXPECT_EQ(localizer.InlierBound({0, 2, 3, 4}, g), 2);
  EXPECT_EQ(localizer.InlierBound({3, 4}, g), 2);
  EXPECT_EQ(localizer.InlierBound({3, 5}, g), 1);
  EXPECT_EQ(localizer.InlierBound({}, g), 0);
  o.verify.max_angle_error_deg = 10;
  EXPECT_EQ(Localizer(m.db, o).InlierBound({0, 1, 2, 3, 4, 5}, g), 2);
}

TEST(Voting, ARepeatedGroundIsNotLocalizedOnTheRepeat) {
  // A 1000 x 900 px block of ground that the map also holds 5000 px to the right.
  const Eigen::Vector2d block(3000.0, 3000.0), size(1000.0, 900.0), shift(5000.0, 0.0);
  const SyntheticMap m = MakeMap(27000, 11, block, size, shift);
  const Rigid2 on_repeat(0.3, 3200.0, 3100.0);  // the 640 x 512 frame lies inside the block
  // With one neighbour the exact copies tie and one copy takes every match; two neighbours
  // (the default) show both copies to the verdict.
  for (int neighbours : {2, 3}) {
    LocateOptions o;
    o.search.neighbours = neighbours;
    const Localizer localizer(m.db, o);
    const LocateResult r = localizer.Locate(MakeQuery(m, on_repeat, 40, 400, 12));
    EXPECT_FALSE(r.localized) << neighbours << " neighbours: claimed " << r.map_from_frame.t.transpose();
    EXPECT_EQ(r.reason.rfind("ambiguous", 0), 0u) << r.reason;
    EXPECT_GE(r.second_inliers, 10) << "the copy should be found as the competing pose";
    // A frame half on the block and half off it has evidence of its own: localized, right.
    const Rigid2 half_on(0.3, 3700.0, 3100.0);
    const LocateResult h = localizer.Locate(MakeQuery(m, half_on, 40, 400, 13));
    ASSERT_TRUE(h.localized) << neighbours << " neighbours: " << h.reason;
    EXPECT_LT((h.map_from_frame.t - half_on.t).norm(), 1.0);
  }
}

TEST(Voting, ClutterAloneIsNotLocalized) {
  const SyntheticMap m = MakeMap(27000, 5);
  const Localizer localizer(m.db, LocateOptions());
  const FeatureSet q = MakeQuery(m, Rigid2(0.0, 1000.0, 1000.0), 0, 1500, 9);
  const LocateResult r = localizer.Locate(q);
  EXPECT_FALSE(r.localized);
  EXPECT_FALSE(r.reason.empty());
  FeatureSet empty;
  empty.descriptors = cv::Mat(0, kDim, CV_32F);
  EXPECT_FALSE(localizer.Locate(empty).localized);
}

}  // namespace
}  // namespace mgps
