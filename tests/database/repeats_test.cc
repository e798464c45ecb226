// The map's own repeats (repeats.h): a map image that shows the same ground pattern as another
// gets its features flagged, and a query that only the flagged features support comes out "not
// localized", even when the sparse database holds its matches at the wrong copy alone.
#include <random>

#include <gtest/gtest.h>

#include "database/localizer.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "database/repeats.h"

namespace mgps {
namespace {

constexpr int kW = 640, kH = 512, kPerImage = 80;

// Nine 640 x 512 map images 1000 px apart; image 7 shows exactly what image 1 shows.
struct RepeatMap {
  std::vector<DatabaseSource> sources;
  std::vector<FeatureSet> full;
  MapDatabase db;
};

FeatureSet RandomFrame(std::mt19937_64* rng) {
  std::uniform_real_distribution<float> x(20, kW - 20), y(20, kH - 20), a(-3.0f, 3.0f), s(4.0f, 40.0f);
  std::normal_distribution<float> n(0.0f, 1.0f);
  FeatureSet f;
  f.descriptors = cv::Mat(kPerImage, 128, CV_32F);
  for (int i = 0; i < kPerImage; ++i) {
    f.keypoints.push_back({x(*rng), y(*rng), a(*rng), s(*rng), 1.0f});
    for (int c = 0; c < 128; ++c) f.descriptors.at<float>(i, c) = n(*rng);
    cv::normalize(f.descriptors.row(i), f.descriptors.row(i));
  }
  return f;
}

RepeatMap MakeRepeatMap() {
  RepeatMap m;
  std::mt19937_64 rng(5);
  for (int i = 0; i < 9; ++i) {
    m.sources.push_back({"f" + std::to_string(i), Sim2(1.0, 0.0, Eigen::Vector2d(1000.0 * (i % 3), 1000.0 * (i / 3)))});
    m.full.push_back(i == 7 ? m.full[1] : RandomFrame(&rng));
  }
  cv::Mat all;
  for (const FeatureSet& f : m.full) all.push_back(f.descriptors);
  BuildDbOptions o;
  o.features_per_image = 30;  // sparse: each copy keeps its own random 30 of the 80
  o.dims = 16;
  o.threads = 1;
  m.db = BuildMapDatabase(m.sources, [&](size_t i) { return m.full[i]; }, TrainPca(all, 32), o);
  m.db.frame_width = kW;
  m.db.frame_height = kH;
  return m;
}

// The frame keypoints (with full descriptors) of image i's stored features.
std::vector<int> StoredOf(const RepeatMap& m, int i) {
  std::vector<int> out;
  const Eigen::Vector2d o = m.sources[i].map_from_frame.t;
  for (const DatabaseFeature& d : m.db.features) {
    if (static_cast<int>(d.image) != i) continue;
    for (int k = 0; k < kPerImage; ++k)
      if (std::abs(m.full[i].keypoints[k].x + o.x() - d.x) < 0.01 && std::abs(m.full[i].keypoints[k].y + o.y() - d.y) < 0.01)
        out.push_back(k);
  }
  std::sort(out.begin(), out.end());
  return out;
}

FeatureSet Subset(const FeatureSet& f, const std::vector<int>& keep) {
  FeatureSet out;
  out.descriptors = cv::Mat(0, f.dim(), CV_32F);
  for (int k : keep) {
    out.keypoints.push_back(f.keypoints[k]);
    out.descriptors.push_back(f.descriptors.row(k));
  }
  return out;
}

TEST(Repeats, FlagsBothCopiesAndNothingElse) {
  RepeatMap m = MakeRepeatMap();
  RepeatCheckOptions ro;
  ro.threads = 2;
  const RepeatCheckSummary s = MarkRepeats(&m.db, [&](size_t i) { return m.full[i]; }, ro);
  EXPECT_EQ(s.images_repeated, 2u);
  ASSERT_EQ(m.db.repeated.size(), m.db.features.size());
  size_t on_copies = 0;
  for (size_t i = 0; i < m.db.features.size(); ++i) {
    const uint32_t im = m.db.features[i].image;
    if (m.db.repeated[i]) {
      EXPECT_TRUE(im == 1 || im == 7) << "feature of image " << im << " flagged";
      ++on_copies;
    }
  }
  EXPECT_EQ(on_copies, s.features_repeated);
  EXPECT_GE(on_copies, 30u);  // most of the 60 stored on the two copies
}

TEST(Repeats, AQuerySupportedOnlyByARepeatIsNotLocalized) {
  RepeatMap m = MakeRepeatMap();
  // The query sees image 1's ground, but only the features the database stored at image 7's
  // copy (and not at image 1): alone, the database puts it at image 7.
  std::vector<int> at1 = StoredOf(m, 1), at7 = StoredOf(m, 7), only7;
  std::set_difference(at7.begin(), at7.end(), at1.begin(), at1.end(), std::back_inserter(only7));
  ASSERT_GE(only7.size(), 12u);
  const FeatureSet query = Subset(m.full[1], only7);
  {
    const Localizer unchecked(m.db, LocateOptions());
    const LocateResult r = unchecked.Locate(query);
    ASSERT_TRUE(r.localized) << r.reason;  // the trap: a confident pose at the wrong copy
    EXPECT_NEAR(r.map_from_frame.t.x(), m.sources[7].map_from_frame.t.x(), 1.0);
  }
  RepeatCheckOptions ro;
  ro.threads = 1;
  MarkRepeats(&m.db, [&](size_t i) { return m.full[i]; }, ro);
  const Localizer checked(m.db, LocateOptions());
  const LocateResult r = checked.Locate(query);
  EXPECT_FALSE(r.localized);
  EXPECT_NE(r.reason.find("holds twice"), std::string::npos) << r.reason;
  // A query on unique ground still localizes.
  const LocateResult u = checked.Locate(Subset(m.full[4], StoredOf(m, 4)));
  ASSERT_TRUE(u.localized) << u.reason;
  EXPECT_NEAR(u.map_from_frame.t.x(), m.sources[4].map_from_frame.t.x(), 1.0);
  EXPECT_NEAR(u.map_from_frame.t.y(), m.sources[4].map_from_frame.t.y(), 1.0);
}

}  // namespace
}  // namespace mgps
