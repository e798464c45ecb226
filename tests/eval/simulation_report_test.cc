// The report of a simulate-path run (`mgps report --simulation`): its tables come from the run's
// summary.json, its figure is the run's paths.png, and bad or clashing inputs are refused.
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "eval/report.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

const char* kSummary = R"({"path": "figure-eight", "path_length_mm": 20000.0,
  "ground": {"texture": "asphalt", "hard_day": true},
  "frames": 401, "modes": {"tracked": 398, "global": 2, "lost": 1},
  "fix_error_rms_mm": 0.0321, "fix_error_max_mm": 0.1619,
  "cross_track": {"fused": {"rms_mm": 0.3987, "max_mm": 2.2203, "final_mm": -0.026, "duration_s": 40.0},
                  "odometry_only": {"rms_mm": 208.5405, "max_mm": 685.2596, "final_mm": -671.5852, "duration_s": 39.32}}})";

class SimulationReport : public ::mgps::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    fs::create_directories(dir_ / "sim");
    WriteFileAtomic(Path("sim/summary.json"), kSummary);
    std::vector<uchar> png;
    cv::imencode(".png", cv::Mat(20, 30, CV_8UC3, cv::Scalar(10, 200, 30)), png);
    png_.assign(png.begin(), png.end());
    WriteFileAtomic(Path("sim/paths.png"), png_);
    options_.sim_dir = Path("sim");
    options_.out_dir = Path("report");
  }
  std::string png_;
  SimulationReportOptions options_;
};

TEST_F(SimulationReport, TablesComeFromTheSummaryAndTheFigureIsTheRunsPaths) {
  const std::string html = WriteSimulationReport(options_);
  EXPECT_EQ(html, Path("report/report.html"));
  const std::string md = ReadFileBytes(Path("report/report.md"));
  EXPECT_NE(md.find("# mgps simulate-path: figure-eight, 20.00 m on asphalt (hard day)"), std::string::npos) << md;
  EXPECT_NE(md.find("| on fixes + odometry | 0.399 | 2.22 | -0.03 | 40.00 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| on odometry alone | 208.541 | 685.26 | -671.59 | 39.32 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 401 | 398 | 2 | 1 | 0.032 | 0.162 |"), std::string::npos) << md;
  EXPECT_EQ(ReadFileBytes(Path("report/paths.png")), png_);
  // The HTML holds the figure itself.
  const std::string page = ReadFileBytes(html);
  EXPECT_NE(page.find("src='data:image/png;base64,"), std::string::npos);
  EXPECT_NE(page.find("<h1>mgps simulate-path: figure-eight"), std::string::npos);
  // A title of one's own.
  options_.title = "robot on asphalt";
  WriteSimulationReport(options_);
  EXPECT_EQ(ReadFileBytes(Path("report/report.md")).rfind("# robot on asphalt\n", 0), 0u);
}

TEST_F(SimulationReport, BadInputsAreRefusedAndNamed) {
  // Not a simulate-path summary (a key missing), then not JSON, then missing.
  WriteFileAtomic(Path("sim/summary.json"), R"({"path": "line"})");
  ::mgps::testing::ExpectRejected([&] { WriteSimulationReport(options_); }, Path("sim/summary.json"),
                                  "not a simulate-path summary");
  WriteFileAtomic(Path("sim/summary.json"), "{\"path\": ");
  ::mgps::testing::ExpectRejected([&] { WriteSimulationReport(options_); }, Path("sim/summary.json"), "malformed JSON");
  fs::remove(Path("sim/summary.json"));
  EXPECT_THROW(WriteSimulationReport(options_), FileError);
  // A figure that is not a PNG.
  WriteFileAtomic(Path("sim/summary.json"), kSummary);
  WriteFileAtomic(Path("sim/paths.png"), "GIF89a...");
  ::mgps::testing::ExpectRejected([&] { WriteSimulationReport(options_); }, Path("sim/paths.png"), "not a PNG");
  EXPECT_FALSE(fs::exists(Path("report")));
  // The run's own folder as the output: its paths.png would be written over itself.
  WriteFileAtomic(Path("sim/paths.png"), png_);
  options_.out_dir = Path("sim");
  EXPECT_THROW(WriteSimulationReport(options_), UsageError);
  EXPECT_EQ(ReadFileBytes(Path("sim/paths.png")), png_);
}

}  // namespace
}  // namespace mgps
