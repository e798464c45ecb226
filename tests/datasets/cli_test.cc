// The mgps program on bad input: a clear message naming the file, and a non-zero exit.
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace {
namespace fs = std::filesystem;

using ::mgps::testing::RunMgps;
using ::mgps::testing::RunResult;

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = ::mgps::testing::FreshTempDir(
        std::string("cli_") + ::testing::UnitTest::GetInstance()->current_test_info()->name());
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string D(const std::string& name) const { return (dir_ / name).string(); }
  // A tiny synthetic capture through the CLI itself.
  void Synth(const std::string& out) {
    const RunResult r = RunMgps("synth --quiet --width 160 --height 128 --area 0.06x0.05 --out " + out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  fs::path dir_;
};

TEST_F(Cli, HelpListsStagesAndFlags) {
  const RunResult r = RunMgps("--help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.output.find("synth"), std::string::npos);
  EXPECT_NE(r.output.find("features"), std::string::npos);
  const RunResult s = RunMgps("synth --help");
  EXPECT_EQ(s.exit_code, 0);
  EXPECT_NE(s.output.find("--session"), std::string::npos);
  EXPECT_NE(s.output.find("[default: asphalt]"), std::string::npos);
  EXPECT_NE(RunMgps("no-such-stage").exit_code, 0);
  const RunResult bad = RunMgps("synth --out " + D("x") + " --texture marble");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("marble"), std::string::npos) << bad.output;
}

TEST_F(Cli, SynthThenFeaturesWorks) {
  Synth(D("cap"));
  const RunResult r = RunMgps("features --capture " + D("cap") + " --work " + D("work"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir_ / "work" / "features" / "frame000000.feat"));
}

TEST_F(Cli, MissingImageIsNamed) {
  Synth(D("cap"));
  fs::remove(dir_ / "cap" / "frames" / "frame000001.png");
  const RunResult r = RunMgps("features --capture " + D("cap") + " --work " + D("work"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frame000001.png"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("missing"), std::string::npos) << r.output;
}

TEST_F(Cli, UnreadableImageIsNamed) {
  Synth(D("cap"));
  std::ofstream(dir_ / "cap" / "frames" / "frame000002.png") << "this is not a png";
  const RunResult r = RunMgps("features --capture " + D("cap") + " --work " + D("work"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frame000002.png"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("cannot decode"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir_ / "work" / "features" / "frame000002.feat"));
}

TEST_F(Cli, ImageOfTheWrongSizeIsNamed) {
  Synth(D("cap"));
  Synth(D("other"));
  const RunResult big = RunMgps("synth --quiet --width 200 --height 128 --area 0.06x0.05 --out " + D("big"));
  ASSERT_EQ(big.exit_code, 0);
  fs::copy_file(dir_ / "big" / "frames" / "frame000000.png", dir_ / "cap" / "frames" / "frame000000.png",
                fs::copy_options::overwrite_existing);
  const RunResult r = RunMgps("features --capture " + D("cap") + " --work " + D("work"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frame000000.png: image is 200x128"), std::string::npos) << r.output;
}

TEST_F(Cli, EmptyCaptureIsRejected) {
  Synth(D("cap"));
  std::ofstream(dir_ / "cap" / "frames.csv") << "index,file,timestamp_us\n";
  const RunResult r = RunMgps("features --capture " + D("cap") + " --work " + D("work"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frames.csv: capture has no frames"), std::string::npos) << r.output;
  const RunResult none = RunMgps("features --capture " + D("nothing") + " --work " + D("work"));
  EXPECT_NE(none.exit_code, 0);
  EXPECT_NE(none.output.find("does not exist"), std::string::npos) << none.output;
}

}  // namespace
