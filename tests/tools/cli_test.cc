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

class Cli : public ::mgps::testing::TempDirTest {
 protected:
  std::string D(const std::string& name) const { return Path(name); }
  // A tiny synthetic capture through the CLI itself.
  void Synth(const std::string& out) {
    const RunResult r = RunMgps("synth --quiet --width 160 --height 128 --area 0.06x0.05 --out " + out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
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

// build-db --shard-m, then locate in the tiles with and without a prior: the summary says which,
// results.csv is the one mgps eval reads (with --db the manifest), a bad prior is refused.
TEST_F(Cli, ShardedMapIsLocatedNearAPriorOrInAllTilesAndEvaluated) {
  const std::string size = " --quiet --width 160 --height 128 --mm-per-px 0.5 --area 0.4x0.2 --seed 9";
  ASSERT_EQ(RunMgps("synth" + size + " --session database --out " + D("db")).exit_code, 0);
  ASSERT_EQ(RunMgps("synth" + size + " --session test --test-frames 12 --out " + D("test")).exit_code, 0);
  ASSERT_EQ(RunMgps("features --quiet --capture " + D("db") + " --work " + D("work")).exit_code, 0);  // for eval
  const RunResult b = RunMgps("build-db --capture " + D("db") + " --work " + D("work") +
                              " --poses truth --no-check-repeats --shard-m 0.15");
  ASSERT_EQ(b.exit_code, 0) << b.output;
  EXPECT_NE(b.output.find("split into"), std::string::npos) << b.output;
  EXPECT_TRUE(fs::exists(dir_ / "work" / "map.mgpsshards"));
  EXPECT_TRUE(fs::exists(dir_ / "work" / "map.txt"));
  // Locates the test capture in the sharded map.
  auto locate = [&](const std::string& flags) {
    return RunMgps("locate --db " + D("work/map.mgpsshards") + " --capture " + D("test") + flags);
  };
  const RunResult all = locate(" --out " + D("all.csv"));
  ASSERT_EQ(all.exit_code, 0) << all.output;
  EXPECT_NE(all.output.find("12 queries searched all tiles (no prior)"), std::string::npos) << all.output;
  // The centre of the map, 1 m around it: every tile again, but near a prior.
  const RunResult near = locate(" --prior-map 400,200 --prior-radius-m 1 --out " + D("near.csv"));
  ASSERT_EQ(near.exit_code, 0) << near.output;
  EXPECT_NE(near.output.find("12 queries searched within 1.0 m of their prior"), std::string::npos) << near.output;
  // Both searched every tile (1 m covers the map), so they give the same verdicts.
  auto localized = [](const std::string& output) {
    const size_t at = output.find("locate: ");
    return at == std::string::npos ? std::string() : output.substr(at, output.find(" localized", at) - at);
  };
  EXPECT_FALSE(localized(all.output).empty());
  EXPECT_EQ(localized(near.output), localized(all.output));
  EXPECT_NE(near.output.find("tiles and"), std::string::npos);
  const RunResult e = RunMgps("eval --results " + D("near.csv") + " --capture " + D("db") + " --work " + D("work") +
                              " --poses truth --db " + D("work/map.mgpsshards") + " --test-capture " + D("test") +
                              " --out " + D("eval"));
  EXPECT_EQ(e.exit_code, 0) << e.output;
  const RunResult bad = locate(" --prior-map 400 --out " + D("bad.csv"));
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("--prior-map expects two numbers"), std::string::npos) << bad.output;
  const RunResult geo = locate(" --prior 40.1,-74.2 --out " + D("geo.csv"));
  EXPECT_EQ(geo.exit_code, 2) << geo.output;
  EXPECT_NE(geo.output.find("no geo anchor"), std::string::npos) << geo.output;
}
