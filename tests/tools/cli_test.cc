// The mgps program on bad input: a clear message naming the file, and a non-zero exit.
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace {
namespace fs = std::filesystem;

using ::mgps::testing::RunMgps;
using ::mgps::testing::RunResult;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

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

TEST_F(Cli, SynthRefusesAnExistingCaptureUnlessForced) {
  Synth(D("cap"));
  const std::string frames = ReadFile(D("cap/frames.csv")), json = ReadFile(D("cap/capture.json"));
  const std::string image = ReadFile(D("cap/frames/frame000000.png"));
  const std::string again = "synth --quiet --width 160 --height 128 --area 0.06x0.05 --seed 9 --out " + D("cap");
  const RunResult refused = RunMgps(again);
  EXPECT_EQ(refused.exit_code, 2) << refused.output;
  EXPECT_NE(refused.output.find("already holds a capture"), std::string::npos) << refused.output;
  EXPECT_NE(refused.output.find("--force"), std::string::npos) << refused.output;
  EXPECT_EQ(ReadFile(D("cap/frames.csv")), frames);
  EXPECT_EQ(ReadFile(D("cap/capture.json")), json);
  EXPECT_EQ(ReadFile(D("cap/frames/frame000000.png")), image);
  // Spelled another way, still the same capture.
  EXPECT_EQ(RunMgps("synth --quiet --width 160 --height 128 --area 0.06x0.05 --out " + D("cap/../cap/.")).exit_code, 2);
  EXPECT_EQ(ReadFile(D("cap/frames.csv")), frames);
  // --force replaces it: another seed, other truth.
  const RunResult forced = RunMgps(again + " --force");
  EXPECT_EQ(forced.exit_code, 0) << forced.output;
  EXPECT_NE(ReadFile(D("cap/frames.csv")), frames);
  EXPECT_NE(ReadFile(D("cap/frames/frame000000.png")), image);
  EXPECT_EQ(RunMgps("features --quiet --capture " + D("cap") + " --work " + D("work")).exit_code, 0);
  // A folder without frames.csv is no capture: written without --force.
  fs::create_directories(dir_ / "empty");
  std::ofstream(dir_ / "empty" / "notes.txt") << "mine\n";
  EXPECT_EQ(RunMgps("synth --quiet --width 160 --height 128 --area 0.06x0.05 --out " + D("empty")).exit_code, 0);
  EXPECT_EQ(ReadFile(D("empty/notes.txt")), "mine\n");
  EXPECT_NE(RunMgps("synth --help").output.find("--force"), std::string::npos);
}

TEST_F(Cli, IntegersThatWouldWrapAreRefused) {
  const RunResult threads = RunMgps("synth --quiet --threads 4294967297 --out " + D("cap"));
  EXPECT_EQ(threads.exit_code, 2);
  EXPECT_NE(threads.output.find("--threads: 4294967297 is out of range"), std::string::npos) << threads.output;
  const RunResult width = RunMgps("synth --quiet --width 160px --out " + D("cap"));
  EXPECT_EQ(width.exit_code, 2);
  EXPECT_NE(width.output.find("--width: expected an integer, got '160px'"), std::string::npos) << width.output;
  EXPECT_FALSE(fs::exists(dir_ / "cap"));
}

}  // namespace
