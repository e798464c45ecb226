// The mosaic as a job array (scripts/slurm/): parts render bands of tile rows of every level, the
// merge assembles them; mosaic.tif has the whole run's pixels at every level (and its bytes but
// for the generation id each run draws anew and the TIFF's DateTime tag, the second it was
// written), preview.png is the whole run's file. The merge
// refuses a part that is missing, damaged, or of other settings or poses.
#include <unistd.h>

#include <filesystem>
#include <regex>
#include <string>
#include <vector>

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "datasets/pose_table.h"
#include "datasets/work_dir.h"
#include "simulation/synth.h"
#include "stitching/mosaic.h"
#include "stitching/mosaic_parts.h"
#include "tests/stitching/mosaic_scene.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;
using ::mgps::testing::ErrorOf;

// Every level of a TIFF, decoded.
std::vector<std::vector<unsigned char>> TiffLevels(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  EXPECT_TRUE(in) << path;
  std::vector<std::vector<unsigned char>> levels;
  if (!in) return levels;
  for (int l = 0; in->seek_subimage(l, 0); ++l) {
    const OIIO::ImageSpec spec = in->spec();
    std::vector<unsigned char> pixels(size_t(spec.width) * spec.height * spec.nchannels);
    EXPECT_TRUE(in->read_image(l, 0, 0, spec.nchannels, OIIO::TypeDesc::UINT8, pixels.data())) << in->geterror();
    levels.push_back(std::move(pixels));
  }
  in->close();
  return levels;
}

// The bytes with every occurrence of `generation` replaced by zeros, and the TIFF's DateTime
// tag ("YYYY:MM:DD HH:MM:SS", the second the file was written) too.
std::string WithoutGeneration(std::string bytes, const std::string& generation) {
  for (size_t at = bytes.find(generation); at != std::string::npos; at = bytes.find(generation, at))
    bytes.replace(at, generation.size(), std::string(generation.size(), '0'));
  static const std::regex kDateTime("[0-9]{4}:[0-9]{2}:[0-9]{2} [0-9]{2}:[0-9]{2}:[0-9]{2}");
  return std::regex_replace(bytes, kDateTime, "0000:00:00 00:00:00");
}

class MosaicParts : public ::mgps::testing::MosaicScene {
 protected:
  void SetUp() override {
    MosaicScene::SetUp();
    options_.mosaic.preview.outlines = true;
  }
  MosaicStageOptions Part(int k, int c) const {
    MosaicStageOptions o = options_;
    o.parts = {k, c};
    o.mosaic.threads = 1 + c % 2;
    return o;
  }
  MosaicStageOptions Merge(int k) const {
    MosaicStageOptions o = options_;
    o.parts = {k, -1};
    o.merge = true;
    return o;
  }
};

TEST_F(MosaicParts, TheOptionsSayPartOrMerge) {
  MosaicStageOptions o = options_;
  EXPECT_TRUE(o.Check());
  o.parts = {3, -1};
  EXPECT_FALSE(o.Check());
  o.merge = true;
  EXPECT_TRUE(o.Check());
  o.parts = {3, 0};
  EXPECT_FALSE(o.Check());
  o.merge = false;
  EXPECT_TRUE(o.Check());
  o.mosaic.tiff = false;
  EXPECT_FALSE(o.Check()) << "parts are parts of the TIFF";
  const auto run = ::mgps::testing::RunMgps("mosaic --capture no-capture --work no-work --chunks 2 --chunk 2");
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("mosaic: chunk must be in 0..1"), std::string::npos) << run.output;
}

TEST_F(MosaicParts, PartsAndMergeGiveTheWholeRunsPixelsAndPreview) {
  const MosaicStageSummary whole = RunMosaicStage(options_);
  ASSERT_GE(whole.levels, 3);
  ASSERT_FALSE(whole.photometry.flat.empty());
  ASSERT_FALSE(whole.photometry.gain.empty());
  const std::string tif = ReadFileBytes(M("mosaic.tif")), png = ReadFileBytes(M("preview.png"));
  const std::string txt = ReadFileBytes(M("mosaic.txt"));
  const std::string generation = ReadMosaicInfo(WorkDir(work_)).generation;
  const auto levels = TiffLevels(M("mosaic.tif"));
  ASSERT_EQ(static_cast<int>(levels.size()), whole.levels);
  const int rows = (whole.height + options_.mosaic.tile - 1) / options_.mosaic.tile;
  ASSERT_GE(rows, 3);
  // One part, a few, and more parts than level 0 has rows of tiles (some parts empty).
  for (int k : {1, 2, 3, rows + 2}) {
    SCOPED_TRACE(std::to_string(k) + " parts");
    fs::remove_all(WorkDir(work_).MosaicPartsDir());
    for (const char* f : {"mosaic.tif", "preview.png", "mosaic.txt"}) fs::remove(M(f));
    int tiles = 0;
    for (int c = k - 1; c >= 0; --c) {
      const MosaicStageSummary part = RunMosaicStage(Part(k, c));
      tiles += part.tiles;
      // The first part estimates the compensation, the others read it.
      EXPECT_EQ(part.photometry_reused, c != k - 1);
      EXPECT_TRUE(fs::exists(WorkDir(work_).MosaicPart(k, c)));
    }
    EXPECT_EQ(tiles, whole.tiles) << "the parts split the tiles of every level";
    EXPECT_FALSE(fs::exists(M("mosaic.tif"))) << "a part writes only its part file";
    const MosaicStageSummary merged = RunMosaicStage(Merge(k));
    EXPECT_TRUE(merged.photometry_reused);
    EXPECT_EQ(merged.levels, whole.levels);
    EXPECT_EQ(merged.tiles, whole.tiles);
    EXPECT_EQ(ReadFileBytes(M("preview.png")), png) << "the preview is the whole run's file";
    EXPECT_TRUE(TiffLevels(M("mosaic.tif")) == levels) << "the pixels of some level differ";
    // The TIFF and mosaic.txt are the whole run's bytes but for the generation id.
    const std::string merged_generation = ReadMosaicInfo(WorkDir(work_)).generation;
    EXPECT_NE(merged_generation, generation);
    // (Compared as booleans: the TIFF's bytes are no message.)
    EXPECT_TRUE(WithoutGeneration(ReadFileBytes(M("mosaic.tif")), merged_generation) == WithoutGeneration(tif, generation));
    EXPECT_EQ(WithoutGeneration(ReadFileBytes(M("mosaic.txt")), merged_generation), WithoutGeneration(txt, generation));
  }
}

TEST_F(MosaicParts, TheMergeRefusesAMissingForeignOrDamagedPart) {
  const WorkDir work(work_);
  for (int c = 0; c < 2; ++c) RunMosaicStage(Part(2, c));
  // Three parts asked, two made.
  const std::string missing = ErrorOf([&] { RunMosaicStage(Merge(3)); });
  EXPECT_NE(missing.find(work.MosaicPart(3, 0)), std::string::npos) << missing;
  EXPECT_NE(missing.find("--chunks 3 --chunk 0"), std::string::npos) << missing;
  // Other settings than the parts'.
  MosaicStageOptions other = Merge(2);
  other.mosaic.feather_px = 32;
  const std::string settings = ErrorOf([&] { RunMosaicStage(other); });
  EXPECT_NE(settings.find(work.MosaicPart(2, 0)), std::string::npos) << settings;
  EXPECT_NE(settings.find("other mosaic settings"), std::string::npos) << settings;
  // Other poses than the parts were made from (moved by a pixel).
  const std::string poses = ReadFileBytes(work.Poses());
  std::vector<FramePose> moved = ReadPoseTable(work.Poses());
  for (FramePose& p : moved) p.map_from_frame.t.x() += 1;
  WritePoseTable(work.Poses(), moved);
  EXPECT_NE(ErrorOf([&] { RunMosaicStage(Merge(2)); }).find("poses"), std::string::npos);
  WriteFileAtomic(work.Poses(), poses);
  // Part 0 in the place of part 1.
  const std::string part0 = ReadFileBytes(work.MosaicPart(2, 0)), part1 = ReadFileBytes(work.MosaicPart(2, 1));
  WriteFileAtomic(work.MosaicPart(2, 1), part0);
  const std::string swapped = ErrorOf([&] { RunMosaicStage(Merge(2)); });
  EXPECT_NE(swapped.find(work.MosaicPart(2, 1)), std::string::npos) << swapped;
  EXPECT_NE(swapped.find("not part 1-of-2"), std::string::npos) << swapped;
  // Truncated, and a tile's bytes damaged.
  WriteFileAtomic(work.MosaicPart(2, 1), part1.substr(0, part1.size() - 5));
  const std::string truncated = ErrorOf([&] { RunMosaicStage(Merge(2)); });
  EXPECT_NE(truncated.find(work.MosaicPart(2, 1)), std::string::npos) << truncated;
  std::string flipped = part1;
  flipped[part1.size() / 2] ^= 0x5a;
  WriteFileAtomic(work.MosaicPart(2, 1), flipped);
  const std::string damaged = ErrorOf([&] { RunMosaicStage(Merge(2)); });
  EXPECT_NE(damaged.find(work.MosaicPart(2, 1)), std::string::npos) << damaged;
  // A foreign file.
  WriteFileAtomic(work.MosaicPart(2, 1), std::string(200, 'x'));
  EXPECT_NE(ErrorOf([&] { RunMosaicStage(Merge(2)); }).find("not an mgps mosaic part"), std::string::npos);
  // None of these left a mosaic; made again, the merge goes through.
  EXPECT_FALSE(fs::exists(M("mosaic.tif")));
  EXPECT_FALSE(fs::exists(M("mosaic.txt")));
  RunMosaicStage(Part(2, 1));
  EXPECT_NO_THROW(RunMosaicStage(Merge(2)));
  EXPECT_NO_THROW(ReadMosaicInfo(work));
}

TEST_F(MosaicParts, PartsRunSideBySideButNotBesideAWholeRunOrTheMerge) {
  const std::string folder = WorkDir(work_).MosaicDir();
  {
    // Part 0 running: part 1 runs beside it; part 0 again, a whole run and the merge are refused.
    const FolderLock shared(folder, FolderLock::Mode::kShared, "mosaic");
    const FolderLock part0(folder, FolderLock::Mode::kExclusive, "mosaic", ".mgps.lock.0-of-2");
    EXPECT_NO_THROW(RunMosaicStage(Part(2, 1)));
    EXPECT_NE(ErrorOf([&] { RunMosaicStage(Part(2, 0)); }).find(".mgps.lock.0-of-2"), std::string::npos);
    EXPECT_NE(ErrorOf([&] { RunMosaicStage(options_); }).find("in use by another mgps process"), std::string::npos);
    EXPECT_NE(ErrorOf([&] { RunMosaicStage(Merge(2)); }).find("in use by another mgps process"), std::string::npos);
  }
  const FolderLock whole(folder, FolderLock::Mode::kExclusive, "mosaic");
  EXPECT_NE(ErrorOf([&] { RunMosaicStage(Part(2, 1)); }).find("in use by another mgps process"), std::string::npos);
}

TEST(MosaicPartFiles, APhotometryFileRoundTrips) {
  const fs::path dir = ::mgps::testing::FreshTempDir("photometry_file");
  Photometry p;
  p.flat = cv::Mat(3, 4, CV_32F);
  for (int k = 0; k < 12; ++k) p.flat.at<float>(k / 4, k % 4) = 1.0f + k / 7.0f;
  p.gain = {0.9, 1.0 / 3.0, 1.2};
  p.corner_ratio = 0.8125;
  p.pairs = 17;
  p.overlap_rms_before = 3.25;
  p.overlap_rms_after = 1.0 / 7.0;
  const std::string path = (dir / "photometry.bin").string();
  WritePhotometryFile(path, p, "settings\n");
  std::string settings;
  const Photometry q = ReadPhotometryFile(path, &settings);
  EXPECT_EQ(settings, "settings\n");
  ASSERT_EQ(q.flat.size(), p.flat.size());
  EXPECT_EQ(cv::norm(q.flat, p.flat, cv::NORM_INF), 0.0);
  EXPECT_EQ(q.gain, p.gain);
  EXPECT_EQ(q.corner_ratio, p.corner_ratio);
  EXPECT_EQ(q.pairs, p.pairs);
  EXPECT_EQ(q.overlap_rms_before, p.overlap_rms_before);
  EXPECT_EQ(q.overlap_rms_after, p.overlap_rms_after);
  fs::resize_file(path, fs::file_size(path) - 3);
  EXPECT_NE(ErrorOf([&] { ReadPhotometryFile(path, nullptr); }).find(path), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mgps
