#include <filesystem>
#include <fstream>
#include <random>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/features.h"
#include "core/options.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

using TempDir = ::mgps::testing::TempDirTest;

FeatureSet RandomSift(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  FeatureSet f;
  f.descriptors.create(n, 128, CV_32F);
  for (int i = 0; i < n; ++i) {
    f.keypoints.push_back({u(rng) * 1280, u(rng) * 1024, u(rng) * 6 - 3, 2 + u(rng) * 20, u(rng)});
    float* row = f.descriptors.ptr<float>(i);
    double norm = 0;
    for (int c = 0; c < 128; ++c) {
      row[c] = u(rng) < 0.3 ? 0.0f : u(rng);
      norm += row[c] * row[c];
    }
    for (int c = 0; c < 128; ++c) row[c] = static_cast<float>(row[c] / std::sqrt(norm));
  }
  return f;
}

void WriteRaw(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary).write(bytes.data(), bytes.size());
}

TEST_F(TempDir, FeatRoundTrip) {
  const FeatureSet f = RandomSift(500, 1);
  WriteFeatures(Path("a.feat"), f);
  const FeatureSet g = ReadFeatures(Path("a.feat"));
  ASSERT_EQ(g.size(), f.size());
  ASSERT_EQ(g.dim(), 128);
  for (size_t i = 0; i < f.size(); ++i) {
    EXPECT_EQ(g.keypoints[i].x, f.keypoints[i].x);
    EXPECT_EQ(g.keypoints[i].angle, f.keypoints[i].angle);
    EXPECT_EQ(g.keypoints[i].scale, f.keypoints[i].scale);
    // uint8 storage: unit vectors survive to within quantisation.
    EXPECT_NEAR(cv::norm(g.descriptors.row(i) - f.descriptors.row(i)), 0.0, 0.01);
    EXPECT_NEAR(cv::norm(g.descriptors.row(i)), 1.0, 1e-5);
  }
  // No temporary file is left beside the output.
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir_)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST_F(TempDir, FeatFloatEncodingForNegativeDescriptors) {
  FeatureSet f = RandomSift(10, 2);
  f.descriptors.at<float>(0, 0) = -0.5f;  // not a SIFT descriptor: stored as float
  WriteFeatures(Path("b.feat"), f);
  const FeatureSet g = ReadFeatures(Path("b.feat"));
  EXPECT_EQ(cv::norm(g.descriptors - f.descriptors), 0.0);
}

TEST_F(TempDir, EmptyFeatureSetRoundTrips) {
  FeatureSet f;
  f.descriptors = cv::Mat(0, 128, CV_32F);
  WriteFeatures(Path("e.feat"), f);
  EXPECT_EQ(ReadFeatures(Path("e.feat")).size(), 0u);
}

TEST_F(TempDir, ReadersRejectBadFiles) {
  WriteFeatures(Path("good.feat"), RandomSift(50, 3));
  const std::string good = ReadFileBytes(Path("good.feat"));
  auto expect_reject = [&](const std::string& name, const std::string& bytes, const std::string& why) {
    WriteRaw(Path(name), bytes);
    try {
      ReadFeatures(Path(name));
      FAIL() << "accepted " << name;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(Path(name)), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
    }
  };
  expect_reject("truncated.feat", good.substr(0, good.size() - 7), "truncated");
  expect_reject("header_only.feat", good.substr(0, 20), "truncated");
  expect_reject("empty.feat", "", "truncated");
  std::string foreign = good;
  foreign.replace(0, 8, "NOTMGPS!");
  expect_reject("foreign.feat", foreign, "wrong magic");
  expect_reject("png.feat", std::string("\x89PNG\r\n\x1a\n", 8) + std::string(100, 'x'), "wrong magic");
  std::string version = good;
  version[8] = 99;
  expect_reject("version.feat", version, "version 99");
  std::string corrupt = good;
  corrupt[good.size() / 2] ^= 0x5a;
  expect_reject("corrupt.feat", corrupt, "checksum");
  expect_reject("trailing.feat", good + "xx", "trailing");
  EXPECT_THROW(ReadFeatures(Path("missing.feat")), FileError);
}

TEST_F(TempDir, FuzzedFeatFilesNeverCrash) {
  WriteFeatures(Path("good.feat"), RandomSift(20, 4));
  const std::string good = ReadFileBytes(Path("good.feat"));
  std::mt19937_64 rng(9);
  int rejected = 0;
  for (int trial = 0; trial < 300; ++trial) {
    std::string b = good;
    const int flips = 1 + trial % 4;
    for (int k = 0; k < flips; ++k) b[rng() % b.size()] ^= static_cast<char>(1 + rng() % 255);
    if (trial % 3 == 0) b.resize(rng() % b.size());
    WriteRaw(Path("fuzz.feat"), b);
    try {
      ReadFeatures(Path("fuzz.feat"));
    } catch (const FileError&) {
      ++rejected;
    }
  }
  EXPECT_EQ(rejected, 300);  // every mutation is caught by size or checksum
}

TEST(ArgParser, ParsesTypedFlagsAndConfig) {
  int n = 3;
  double x = 0.5;
  std::string s = "a";
  bool b = false;
  uint64_t seed = 7;
  ArgParser p("test", "desc");
  p.Add("n", &n, "an int");
  p.Add("x", &x, "a double");
  p.Add("s", &s, "a string");
  p.Add("b", &b, "a bool");
  p.Add("seed", &seed, "a seed");
  const std::string config = (fs::temp_directory_path() / ("mgps_args_" + std::to_string(::getpid()) + ".conf")).string();
  std::ofstream(config) << "# comment\nn = 10\ns = from_config\n";
  const char* argv[] = {"test", "--config", config.c_str(), "--x=2.25", "--s", "cli", "--b", "--seed", "99"};
  ASSERT_TRUE(p.Parse(9, argv));
  EXPECT_EQ(n, 10);
  EXPECT_EQ(x, 2.25);
  EXPECT_EQ(s, "cli");  // the command line wins over the config file
  EXPECT_TRUE(b);
  EXPECT_EQ(seed, 99u);
  EXPECT_TRUE(p.WasSet("n"));
  EXPECT_NE(p.Help().find("[default: 3]"), std::string::npos);
  fs::remove(config);
}

TEST(ArgParser, RejectsBadInput) {
  int n = 0;
  std::string req;
  auto make = [&]() {
    auto p = std::make_unique<ArgParser>("t", "d");
    p->Add("n", &n, "int");
    p->AddRequired("req", &req, "needed");
    return p;
  };
  const char* unknown[] = {"t", "--req", "x", "--nope", "1"};
  EXPECT_THROW(make()->Parse(5, unknown), UsageError);
  const char* bad_int[] = {"t", "--req", "x", "--n", "abc"};
  EXPECT_THROW(make()->Parse(5, bad_int), UsageError);
  const char* missing_value[] = {"t", "--req", "x", "--n"};
  EXPECT_THROW(make()->Parse(4, missing_value), UsageError);
  const char* missing_required[] = {"t", "--n", "3"};
  EXPECT_THROW(make()->Parse(3, missing_required), UsageError);
  const char* no_bool[] = {"t", "--req", "x", "--no-n"};
  EXPECT_THROW(make()->Parse(4, no_bool), UsageError);
}

TEST(ArgParser, IntegersAreRangeCheckedNotWrapped) {
  int dims = 16, threads = 0;
  uint64_t seed = 7;
  double x = 0.5;
  auto parse = [&](const std::string& flag, const std::string& value) {
    ArgParser p("t", "d");
    p.Add("dims", &dims, "int");
    p.Add("threads", &threads, "int");
    p.Add("seed", &seed, "uint64");
    p.Add("x", &x, "double");
    const std::string arg = "--" + flag;
    const char* argv[] = {"t", arg.c_str(), value.c_str()};
    p.Parse(3, argv);
  };
  // The whole range of each type, and nothing wrapped into it.
  parse("dims", "2147483647");
  EXPECT_EQ(dims, 2147483647);
  parse("dims", "-2147483648");
  EXPECT_EQ(dims, -2147483648LL);
  parse("dims", "+8");
  EXPECT_EQ(dims, 8);
  parse("seed", "18446744073709551615");
  EXPECT_EQ(seed, 18446744073709551615ull);
  dims = 16;
  threads = 0;
  seed = 7;
  for (const auto& [flag, value] :
       std::vector<std::pair<std::string, std::string>>{{"dims", "4294967312"},  // 2^32 + 16
                                                        {"threads", "4294967297"},  // 2^32 + 1
                                                        {"dims", "2147483648"},
                                                        {"dims", "-2147483649"},
                                                        {"dims", "12abc"},
                                                        {"dims", "12 "},
                                                        {"dims", " 12"},
                                                        {"dims", "1.5"},
                                                        {"dims", "0x10"},
                                                        {"dims", ""},
                                                        {"dims", "+-3"},
                                                        {"seed", "18446744073709551616"},
                                                        {"seed", "-1"},
                                                        {"seed", "+-1"},
                                                        {"seed", "99999999999999999999999"},
                                                        {"x", "1e999"},
                                                        {"x", "2.5x"},
                                                        {"x", " 2.5"}}) {
    try {
      parse(flag, value);
      ADD_FAILURE() << "--" << flag << " " << value << " was accepted";
    } catch (const UsageError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("--" + flag), std::string::npos) << what;
      EXPECT_NE(what.find(value), std::string::npos) << what;
    }
  }
  EXPECT_EQ(dims, 16);
  EXPECT_EQ(threads, 0);
  EXPECT_EQ(seed, 7u);
  EXPECT_EQ(x, 0.5);
  // Out of range says so, with the type's range.
  try {
    parse("dims", "4294967312");
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("out of range"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("2147483647"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mgps
