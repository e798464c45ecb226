// Region partition (cover, ownership, overlap) and the region poses file (round trip, errors).
#include <unistd.h>

#include <filesystem>
#include <map>
#include <set>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "datasets/work_dir.h"
#include "stitching/regions.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// A zig-zag of `sweeps` sweeps of `per_sweep` frames, chained poses turning round each sweep.
void ZigZag(int sweeps, int per_sweep, Capture* capture, std::vector<FramePose>* poses) {
  for (int s = 0; s < sweeps; ++s)
    for (int k = 0; k < per_sweep; ++k) {
      FrameRecord f;
      f.index = s * per_sweep + k;
      capture->frames.push_back(f);
      FramePose p;
      p.index = f.index;
      p.map_from_frame = Rigid2(s % 2 ? M_PI + 0.01 * k : 0.02 * k, 300.0 * k, 600.0 * s);
      poses->push_back(p);
    }
}

TEST(Regions, SweepsAreDetectedAndEveryFrameHasOneOwner) {
  Capture capture;
  std::vector<FramePose> poses;
  ZigZag(10, 7, &capture, &poses);
  EXPECT_EQ(DetectSweeps(capture, poses).size(), 10u);
  RegionOptions o;
  o.regions = 4;
  const std::vector<Region> regions = PartitionRegions(capture, poses, o);
  ASSERT_EQ(regions.size(), 4u);
  std::map<FrameId, int> owners;
  for (const Region& r : regions) {
    const std::set<FrameId> in(r.frames.begin(), r.frames.end());
    for (FrameId f : r.core) {
      ++owners[f];
      EXPECT_TRUE(in.count(f));
    }
    EXPECT_GT(r.frames.size(), r.core.size());  // every region has overlap
  }
  EXPECT_EQ(owners.size(), capture.frames.size());
  for (const auto& kv : owners) EXPECT_EQ(kv.second, 1);
  // Neighbours share two whole sweeps (one each side's overlap).
  std::set<FrameId> a(regions[1].frames.begin(), regions[1].frames.end());
  int shared = 0;
  for (FrameId f : regions[2].frames) shared += a.count(f);
  EXPECT_EQ(shared, 14);
}

TEST(Regions, FewSweepsFallBackToRunsOfFrames) {
  Capture capture;
  std::vector<FramePose> poses;
  ZigZag(1, 40, &capture, &poses);
  RegionOptions o;
  o.regions = 3;
  const std::vector<Region> regions = PartitionRegions(capture, poses, o);
  ASSERT_EQ(regions.size(), 3u);
  size_t owned = 0;
  for (const Region& r : regions) owned += r.core.size();
  EXPECT_EQ(owned, 40u);
  RegionOptions bad;
  bad.regions = 0;
  EXPECT_FALSE(bad.Check());
}

TEST(RegionPoses, RoundTripAndBadFiles) {
  const fs::path dir = ::mgps::testing::FreshTempPath("regions");
  RegionPoses r;
  r.region = 2;
  r.num_regions = 4;
  for (int k = 0; k < 3; ++k) {
    FramePose p;
    p.index = 10 + k;
    p.map_from_frame = Rigid2(0.5 * k, 10.0 * k, -3.0 * k);
    p.component = k / 2;
    p.residual = 0.1 * k;
    p.scale = 1.0 + 0.001 * k;
    r.poses.push_back(p);
    r.core.push_back(k != 1);
  }
  r.rejected_pairs = {{10, 12}};
  const std::string path = WorkDir(dir.string()).RegionPoses(2);
  WriteRegionPoses(path, r);
  EXPECT_TRUE(fs::exists(path + ".csv"));
  const RegionPoses b = ReadRegionPoses(path);
  EXPECT_EQ(b.region, 2);
  EXPECT_EQ(b.num_regions, 4);
  ASSERT_EQ(b.poses.size(), 3u);
  EXPECT_EQ(b.core, r.core);
  EXPECT_EQ(b.rejected_pairs, r.rejected_pairs);
  EXPECT_DOUBLE_EQ(b.poses[2].scale, 1.002);
  EXPECT_DOUBLE_EQ(b.poses[2].map_from_frame.t.y(), -6.0);
  EXPECT_EQ(b.poses[2].component, 1);
  EXPECT_EQ(b.poses[2].region, 2);
  std::string bytes = ReadFileBytes(path);
  bytes.resize(bytes.size() - 5);
  WriteFileAtomic(path, bytes);
  EXPECT_THROW(ReadRegionPoses(path), FileError);
  try {
    ReadRegionPoses(WorkDir(dir.string()).RegionPoses(7));
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("run mgps optimize"), std::string::npos);
  }
}

}  // namespace
}  // namespace mgps
