// Inputs that are not files: devices and FIFOs given where a file is read must end with an
// error after a bounded read; the features stage's cheap look at a cached .feat; the folder lock;
// CSV quoting.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/features.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "tests/test_util.h"

namespace mgps {
namespace {

using ::mgps::testing::ErrorOf;
namespace fs = std::filesystem;

using Hostile = ::mgps::testing::TempDirTest;

constexpr char kMagic[8] = {'M', 'G', 'P', 'S', 'T', 'E', 'S', 'T'};

// The 32-byte header of a version 1 file of kMagic that claims `payload` bytes (checksum 0),
// then `tail`.
std::string HeaderClaiming(uint64_t payload, const std::string& tail = "") {
  ByteWriter w;
  w.PutBytes(kMagic, 8);
  w.Put<uint32_t>(1);
  w.Put<uint32_t>(0);
  w.Put<uint64_t>(payload);
  w.Put<uint64_t>(0);
  w.PutBytes(tail.data(), tail.size());
  return w.bytes();
}

TEST_F(Hostile, DevZeroIsRefusedAfterItsHeader) {
  // /dev/zero never ends: the binary reader stops at its header (wrong magic), the text reader
  // at its bound.
  const std::string e = ErrorOf([] { ReadBinaryFile("/dev/zero", kMagic, 1, 1); });
  EXPECT_NE(e.find("/dev/zero"), std::string::npos) << e;
  EXPECT_NE(e.find("wrong magic"), std::string::npos) << e;
  const std::string t = ErrorOf([] { ReadFileBytes("/dev/zero", 1 << 20); });
  EXPECT_NE(t.find("larger than 1048576 bytes"), std::string::npos) << t;
  EXPECT_NE(ErrorOf([] { ReadFeatures("/dev/zero"); }).find("/dev/zero"), std::string::npos);
  // A folder is no file.
  EXPECT_NE(ErrorOf([&] { ReadFileBytes(dir_.string()); }).find("is a folder"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { ReadFeatures(dir_.string()); }).find("is a folder"), std::string::npos);
  // A regular file beyond the bound is refused by its size, before reading.
  WriteFileAtomic(Path("big.csv"), std::string(5000, 'x'));
  EXPECT_NE(ErrorOf([&] { ReadFileBytes(Path("big.csv"), 4096); }).find("larger than 4096"), std::string::npos);
  EXPECT_EQ(ReadFileBytes(Path("big.csv"), 5000).size(), 5000u);
}

TEST_F(Hostile, AFifoWithALyingHeaderEndsTruncated) {
  // A valid header that claims 2^35 payload bytes, then 10 bytes and the end of the stream: the
  // reader fails on what arrived, without allocating what the header claims.
  const std::string fifo = Path("in.fifo");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  std::thread writer([&] { std::ofstream(fifo, std::ios::binary) << HeaderClaiming(uint64_t(1) << 35, "0123456789"); });
  const std::string e = ErrorOf([&] { ReadBinaryFile(fifo, kMagic, 1, 1); });
  writer.join();
  EXPECT_NE(e.find("truncated"), std::string::npos) << e;
  EXPECT_NE(e.find("file has 10"), std::string::npos) << e;
  // A claim beyond any file is refused from the header alone.
  std::thread writer2([&] { std::ofstream(fifo, std::ios::binary) << HeaderClaiming(~uint64_t(0)); });
  const std::string e2 = ErrorOf([&] { ReadBinaryFile(fifo, kMagic, 1, 1); });
  writer2.join();
  EXPECT_NE(e2.find("more than the"), std::string::npos) << e2;
  // And a whole file through a FIFO reads as from a regular file.
  WriteBinaryFile(Path("ok.bin"), kMagic, 1, "payload");
  const std::string bytes = ReadFileBytes(Path("ok.bin"));
  std::thread writer3([&] { std::ofstream(fifo, std::ios::binary) << bytes; });
  std::string payload;
  EXPECT_NO_THROW(payload = ReadBinaryFile(fifo, kMagic, 1, 1));
  writer3.join();
  EXPECT_EQ(payload, "payload");
}

TEST_F(Hostile, InspectFeatureFileJudgesACachedFileByItsHeader) {
  FeatureSet f;
  f.keypoints = {{1, 2, 0.5f, 3, 0.1f}, {4, 5, -0.5f, 6, 0.2f}};
  f.descriptors = cv::Mat::ones(2, 128, CV_32F) / std::sqrt(128.0f);
  WriteFeatures(Path("a.feat"), f, 77);
  FeatureFileInfo info = InspectFeatureFile(Path("a.feat"));
  EXPECT_EQ(info.problem, "");
  EXPECT_EQ(info.n, 2u);
  EXPECT_EQ(info.dim, 128u);
  EXPECT_EQ(info.settings_tag, 77u);
  uint32_t tag = 0;
  EXPECT_EQ(ReadFeatures(Path("a.feat"), &tag).size(), 2u);
  EXPECT_EQ(tag, 77u);
  const std::string bytes = ReadFileBytes(Path("a.feat"));
  WriteFileAtomic(Path("a.feat"), bytes.substr(0, bytes.size() - 1));
  EXPECT_NE(InspectFeatureFile(Path("a.feat")).problem, "");
  WriteFileAtomic(Path("a.feat"), bytes.substr(0, 20));
  EXPECT_NE(InspectFeatureFile(Path("a.feat")).problem, "");
  EXPECT_EQ(InspectFeatureFile(Path("none.feat")).problem, "missing");
  EXPECT_NE(InspectFeatureFile("/dev/zero").problem, "");
  EXPECT_NE(FeatureSettingsTag("a"), FeatureSettingsTag("b"));
  EXPECT_NE(FeatureSettingsTag(""), 0u);
}

TEST_F(Hostile, AFolderLockAdmitsOneWriterOrManyReaders) {
  const std::string work = Path("work/features");
  {
    const FolderLock writer(work, FolderLock::Mode::kExclusive, "features");
    const std::string e = ErrorOf([&] { FolderLock second(work, FolderLock::Mode::kExclusive, "features"); });
    EXPECT_NE(e.find(work), std::string::npos) << e;
    EXPECT_NE(e.find("in use by another mgps process"), std::string::npos) << e;
    EXPECT_NE(e.find("pid " + std::to_string(::getpid())), std::string::npos) << e;
    EXPECT_NE(ErrorOf([&] { FolderLock reader(work, FolderLock::Mode::kShared, "build-db"); }), "");
  }
  {
    const FolderLock a(work, FolderLock::Mode::kShared, "build-db");
    const FolderLock b(work, FolderLock::Mode::kShared, "build-db");
    EXPECT_NE(ErrorOf([&] { FolderLock writer(work, FolderLock::Mode::kExclusive, "features"); }), "");
  }
  // Released with its holder (also when a process dies: the kernel drops the lock).
  EXPECT_NO_THROW(FolderLock(work, FolderLock::Mode::kExclusive, "features"));
  const pid_t child = fork();
  if (child == 0) {
    // Holds the lock and dies without a destructor.
    new FolderLock(work, FolderLock::Mode::kExclusive, "features");
    _exit(0);
  }
  int status = 0;
  waitpid(child, &status, 0);
  EXPECT_NO_THROW(FolderLock(work, FolderLock::Mode::kExclusive, "features"));
}

TEST_F(Hostile, CsvQuotingRoundTrips) {
  for (const std::string& cell : {std::string("plain"), std::string("a,b"), std::string("say \"hi\", twice"),
                                 std::string("\""), std::string("")}) {
    const std::string line = CsvQuote(cell) + "," + CsvQuote(cell, true);
    const std::vector<std::string> cells = SplitCsvLine(line);
    ASSERT_EQ(cells.size(), 2u) << line;
    EXPECT_EQ(cells[0], cell) << line;
    EXPECT_EQ(cells[1], cell) << line;
  }
  EXPECT_EQ(CsvQuote("plain"), "plain");
  EXPECT_EQ(CsvQuote("plain", true), "\"plain\"");
}

TEST_F(Hostile, ImageSizesComeFromTheHeaderBeforeDecoding) {
  const cv::Mat image(37, 53, CV_8U, cv::Scalar(7));
  for (const char* ext : {".png", ".pgm", ".jpg"}) {
    const std::string path = Path(std::string("im") + ext);
    WriteImage(path, image);
    int w = 0, h = 0;
    ASSERT_TRUE(PeekImageSize(path, &w, &h)) << ext;
    EXPECT_EQ(w, 53) << ext;
    EXPECT_EQ(h, 37) << ext;
    EXPECT_EQ(ReadGrayImage(path, 53 * 37).cols, 53);
    EXPECT_NE(ErrorOf([&] { ReadGrayImage(path, 53 * 37 - 1); }).find("53x37 px, more than"), std::string::npos);
  }
  // A PNG whose header declares 100000 x 100000 px over a few bytes: refused from the header
  // (decoding would need 10 GB).
  std::string png = ReadFileBytes(Path("im.png"));
  const unsigned char big[8] = {0, 1, 0x86, 0xa0, 0, 1, 0x86, 0xa0};
  png.replace(16, 8, reinterpret_cast<const char*>(big), 8);
  WriteFileAtomic(Path("huge.png"), png);
  int w = 0, h = 0;
  ASSERT_TRUE(PeekImageSize(Path("huge.png"), &w, &h));
  EXPECT_EQ(w, 100000);
  const std::string e = ErrorOf([&] { ReadGrayImage(Path("huge.png"), 1 << 24); });
  EXPECT_NE(e.find("100000x100000 px, more than"), std::string::npos) << e;
  WriteFileAtomic(Path("junk.png"), "not an image");
  EXPECT_FALSE(PeekImageSize(Path("junk.png"), &w, &h));
}

}  // namespace
}  // namespace mgps
