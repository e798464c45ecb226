#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <unistd.h>

#include <gtest/gtest.h>

#include "mapping/feature_stage.h"
#include "datasets/microgps.h"
#include "simulation/synth.h"
#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/image_io.h"
#include "eval/coherence.h"
#include "eval/conditions.h"
#include "eval/eval_stage.h"
#include "eval/report.h"
#include "eval/protocol.h"
#include "database/results_file.h"
#include "database/stages.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// A small synthetic map (features of every frame) and a test session over the same ground.
class ProtocolTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = ::mgps::testing::FreshTempPath("eval_protocol");
    SynthOptions o = ::mgps::testing::SceneOptions("asphalt", 480, 384, 0.2, 0.16, 7);
    map_ = new Capture(GenerateCapture(o, (root_ / "db").string()));
    o.session = "test";
    o.test.frames = 4;
    o.test.occluded_fraction = 0.0;
    test_ = new Capture(GenerateCapture(o, (root_ / "test").string()));
    FeatureStageOptions fo;
    fo.threads = 2;
    RunFeatureStage(::mgps::testing::InFolders(fo, map_->dir, (root_ / "work").string()));
  }
  static void TearDownTestSuite() {
    delete map_;
    delete test_;
    fs::remove_all(root_);
  }
  // The evaluation of `results` (queries of the test capture at test_dir) against the shared map
  // with its truth as the poses, into root_/out.
  static EvalStageOptions EvalOf(const std::string& results, const std::string& test_dir, const std::string& out) {
    EvalStageOptions o;
    o.results = results;
    o.capture = map_->dir;
    o.work = (root_ / "work").string();
    o.poses = "truth";
    o.test_capture = test_dir;
    o.out_dir = (root_ / out).string();
    return o;
  }

  static fs::path root_;
  static Capture* map_;
  static Capture* test_;
};
fs::path ProtocolTest::root_;
Capture* ProtocolTest::map_ = nullptr;
Capture* ProtocolTest::test_ = nullptr;

TEST_F(ProtocolTest, PassesTheTruePoseAndFlagsShiftedOnes) {
  const std::unique_ptr<MapView> map =
      MapView::FromCapture(*map_, (root_ / "work").string(), MapPosesSource::FromFlag("truth", ""));
  ASSERT_EQ(map->size(), map_->frames.size());
  const ProtocolOptions options;
  int checked = 0;
  for (const FrameRecord& f : test_->frames) {
    const FeatureSet query = ExtractFrameFeatures(test_->ImagePath(f), test_->info.camera, SiftOptions());
    const Rigid2 truth = f.truth_map_from_frame;
    const ProtocolVerdict good = VerifyPrediction(query, truth, *map, options);
    if (good.map_image < 0) continue;  // a test frame near the edge may see too little map
    ++checked;
    EXPECT_TRUE(good.pass) << f.file << ": " << good.reason << " dt " << good.translation_px;
    EXPECT_LT(good.translation_px, 3.0);
    // Shifted by 40 px.
    Rigid2 shifted = truth;
    shifted.t += Eigen::Vector2d(40.0 * std::cos(0.3), 40.0 * std::sin(0.3));
    const ProtocolVerdict moved = VerifyPrediction(query, shifted, *map, options);
    EXPECT_FALSE(moved.pass) << f.file;
    EXPECT_EQ(moved.reason, "translation") << f.file;
    // Turned by 2 degrees about the frame centre.
    const Eigen::Vector2d c(0.5 * (map->width() - 1), 0.5 * (map->height() - 1));
    const Rigid2 turn_about_centre = Rigid2(0, (truth * c)) * Rigid2(2.0 * M_PI / 180.0, 0, 0) *
                                     Rigid2(0, -(truth * c));
    const ProtocolVerdict turned = VerifyPrediction(query, turn_about_centre * truth, *map, options);
    EXPECT_FALSE(turned.pass) << f.file;
    EXPECT_EQ(turned.reason, "rotation") << f.file;
  }
  EXPECT_GE(checked, 2);
}

// The same check with the map given in the public Micro-GPS layout (database.txt + images).
TEST_F(ProtocolTest, WorksOnAMicroGpsLayoutMap) {
  ExportMicroGpsOptions e;
  e.capture = map_->dir;
  e.out = (root_ / "microgps").string();
  ExportMicroGps(e);
  const std::unique_ptr<MapView> map = MapView::FromMicroGps(e.out, SiftOptions());
  ASSERT_EQ(map->size(), map_->frames.size());
  int passed = 0;
  for (const FrameRecord& f : test_->frames) {
    // Micro-GPS images carry no calibration: the query features are taken as they are too.
    FeatureSet query = ExtractSift(ReadGrayImage(test_->ImagePath(f)), SiftOptions());
    const ProtocolVerdict v = VerifyPrediction(query, f.truth_map_from_frame, *map, ProtocolOptions());
    if (v.map_image < 0) continue;
    passed += v.pass;
    Rigid2 shifted = f.truth_map_from_frame;
    shifted.t.y() += 45.0;
    EXPECT_FALSE(VerifyPrediction(query, shifted, *map, ProtocolOptions()).pass) << f.file;
  }
  EXPECT_GE(passed, 2);
}

// Results written by hand: the truth for most queries, one shifted by 40 px, one not localized;
// then the eval stage and the report on them.
TEST_F(ProtocolTest, EvalStageAndReportOnHandWrittenResults) {
  const std::string results = (root_ / "results.csv").string();
  {
    std::ofstream out(results);
    out << "image,localized,x_px,y_px,theta,reason,t_features_ms,t_projection_ms,t_search_ms,t_voting_ms,"
           "t_ransac_ms,t_total_ms\n";
    for (size_t i = 0; i < test_->frames.size(); ++i) {
      const FrameRecord& f = test_->frames[i];
      Rigid2 pose = f.truth_map_from_frame;
      if (i == 1) pose.t.x() += 40.0;
      if (i == 2) {
        out << f.file << ",0,,,,too few inliers,10,1,5,1,1,18\n";
      } else {
        out << f.file << ",1," << pose.t.x() << "," << pose.t.y() << "," << pose.theta << ",,10,1,5,1,1,18\n";
      }
    }
  }
  const EvalStageOptions o = EvalOf(results, test_->dir, "eval");
  const EvalResult r = RunEvalStage(o);
  ASSERT_EQ(r.queries.size(), test_->frames.size());
  EXPECT_EQ(r.summary.localized, test_->frames.size() - 1);
  EXPECT_TRUE(r.summary.has_truth);
  EXPECT_EQ(r.summary.wrong_localized, 1u);  // the shifted one
  EXPECT_FALSE(r.queries[1].truly_correct);
  EXPECT_NEAR(r.queries[1].error.px, 40.0, 1.0);
  EXPECT_FALSE(r.queries[2].outcome.locate.localized);
  EXPECT_EQ(r.summary.pass_wrong, 0u);  // the protocol caught the shifted pose
  EXPECT_EQ(r.summary.dims, 0);          // no --db: unknown
  // The stage wrote its outputs.
  EXPECT_TRUE(fs::exists(root_ / "eval" / "eval.csv"));
  EXPECT_TRUE(fs::exists(root_ / "eval" / "eval.json"));

  cv::Mat heat(60, 80, CV_8UC3, cv::Scalar(0, 0, 255));
  WriteImage((root_ / "heat.png").string(), heat);
  ReportOptions ro;
  ro.eval_dir = (root_ / "eval").string();
  ro.out_dir = (root_ / "report").string();
  ro.heatmap = (root_ / "heat.png").string();
  const std::string html_path = WriteReport(ro);
  const std::string html = ReadFileBytes(html_path);
  const std::string md = ReadFileBytes((root_ / "report" / "report.md").string());
  for (const char* figure : {"poses.png", "errors.png", "sequence.png", "timing.png", "heatmap.png"}) {
    EXPECT_TRUE(fs::exists(root_ / "report" / figure)) << figure;
    EXPECT_GT(fs::file_size(root_ / "report" / figure), 100u) << figure;
    EXPECT_NE(html.find(std::string("alt='") + figure + "'"), std::string::npos) << figure;
    EXPECT_NE(md.find(std::string("](") + figure + ")"), std::string::npos) << figure;
  }
  // Self-contained: every image is embedded, none is referenced by file.
  EXPECT_EQ(html.find("src='poses.png'"), std::string::npos);
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);
  EXPECT_TRUE(fs::exists(root_ / "report" / "report.json"));

  SummaryOptions so;
  so.evals = {(root_ / "eval" / "eval.json").string()};
  so.out_dir = (root_ / "summary").string();
  const std::string table = ReadFileBytes(WriteSummary(so));
  EXPECT_NE(table.find("| asphalt |"), std::string::npos) << table;
  EXPECT_NE(table.find("Rate-16"), std::string::npos);
}

// The per-condition breakdown on hand-made results: the test capture gets hand-set conditions
// (frames.csv condition columns), the results one correct, one shifted, one missed and one
// correct query.
TEST_F(ProtocolTest, EvalBreaksSuccessDownByCondition) {
  ASSERT_EQ(test_->frames.size(), 4u);
  Capture test = *test_;
  test.dir = (root_ / "test-conditions").string();
  fs::create_directories(root_ / "test-conditions");
  fs::copy(root_ / "test" / "frames", root_ / "test-conditions" / "frames", fs::copy_options::recursive);
  for (FrameRecord& f : test.frames) {
    FrameConditions& c = f.conditions;
    c.tilt_deg = 0.4;
    c.motion_blur_px = c.defocus_px = c.jpeg_quality = c.occluder_fraction = c.shadow = 0;
    f.truth_scale = 1.0;
  }
  test.frames[0].conditions.tilt_deg = 1.2;   // tilt and JPEG, correct
  test.frames[0].conditions.jpeg_quality = 40;
  test.frames[1].conditions.motion_blur_px = 6;  // blurred, shifted (wrong)
  test.frames[1].conditions.tilt_deg = 1.0;
  test.frames[2].conditions.shadow = 0.4;     // shadow and occluders, not localized
  test.frames[2].conditions.occluder_fraction = 0.2;
  test.frames[3].truth_scale = 0.98;          // height change only, correct
  WriteCapture(test);

  const std::string results = (root_ / "results-conditions.csv").string();
  const Eigen::Vector2d centre(0.5 * (test.info.camera.width - 1), 0.5 * (test.info.camera.height - 1));
  {
    std::ofstream out(results);
    out << "image,localized,x_px,y_px,theta\n";
    for (size_t i = 0; i < test.frames.size(); ++i) {
      const FrameRecord& f = test.frames[i];
      // The rigid pose that puts the frame centre where the (scaled) truth puts it.
      const Sim2 truth(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t);
      Rigid2 pose(truth.theta, truth * centre - Rigid2(truth.theta, 0, 0) * centre);
      if (i == 1) pose.t.x() += 40.0;
      if (i == 2) {
        out << f.file << ",0,,,\n";
      } else {
        out << f.file << ",1," << pose.t.x() << "," << pose.t.y() << "," << pose.theta << "\n";
      }
    }
  }
  EvalStageOptions o = EvalOf(results, test.dir, "eval-conditions");
  o.variant = "hard day";
  // The dims come from the database the results were located in (eval has no --dims).
  BuildDbStageOptions b;
  b.capture = map_->dir;
  b.work = (root_ / "work").string();
  b.poses = "truth";
  b.out = (root_ / "map8.mgpsdb").string();
  b.db.dims = 8;
  b.db.threads = 2;
  b.check_repeats = false;
  RunBuildDbStage(b);
  o.db = b.out;
  const EvalResult r = RunEvalStage(o);
  EXPECT_EQ(r.summary.dims, 8);
  ASSERT_TRUE(r.queries[0].truly_correct);
  ASSERT_FALSE(r.queries[1].truly_correct);
  ASSERT_TRUE(r.queries[3].truly_correct);
  std::map<std::string, ConditionSuccess> by_name;
  for (const ConditionSuccess& c : r.summary.conditions) by_name[c.name] = c;
  ASSERT_EQ(by_name.size(), ConditionNames().size());
  auto expect = [&](const std::string& name, size_t frames, size_t correct) {
    EXPECT_EQ(by_name[name].frames, frames) << name;
    EXPECT_EQ(by_name[name].correct, correct) << name;
  };
  expect("tilt", 2, 1);  // 1.2 and 1.0 deg; 0.4 is not tilted
  expect("jpeg", 1, 1);
  expect("motion_blur", 1, 0);
  expect("shadow", 1, 0);
  expect("occluders", 1, 0);
  expect("defocus", 0, 0);
  expect("height", 1, 1);
  expect("clean", 0, 0);  // every frame had something
  EXPECT_EQ(by_name["jpeg"].protocol_pass, 1u);
  const std::string json = ReadFileBytes((root_ / "eval-conditions" / "eval.json").string());
  EXPECT_NE(json.find("\"conditions\""), std::string::npos);
  EXPECT_NE(json.find("\"motion_blur\""), std::string::npos);

  // The report shows the breakdown; the summary has one row per run, one column per condition.
  ReportOptions ro;
  ro.eval_dir = (root_ / "eval-conditions").string();
  ro.out_dir = (root_ / "report-conditions").string();
  WriteReport(ro);
  const std::string md = ReadFileBytes((root_ / "report-conditions" / "report.md").string());
  EXPECT_NE(md.find("| tilt >= 1 deg | 2 | 1 | 50.00% |"), std::string::npos) << md;
  SummaryOptions so;
  so.evals = {(root_ / "eval-conditions" / "eval.json").string()};
  so.out_dir = (root_ / "summary-conditions").string();
  const std::string table = ReadFileBytes(WriteSummary(so));
  EXPECT_NE(table.find("| run | clean | height >= 2% | tilt >= 1 deg | motion blur | defocus | occluders | shadow | JPEG |"),
            std::string::npos) << table;
  EXPECT_NE(table.find("| asphalt, 8 dims, hard day | - (0) | 100.00% (1) | 50.00% (2) | 0.00% (1) | - (0) |"),
            std::string::npos) << table;
  EXPECT_TRUE(fs::exists(root_ / "summary-conditions" / "summary_conditions.json"));
  so.matrix = true;
  EXPECT_NE(ReadFileBytes(WriteSummary(so)).find("Success per condition"), std::string::npos);
  // Runs without conditions add no such table.
  EvalResult plain = r;
  plain.summary.conditions.clear();
  fs::create_directories(root_ / "eval-plain");
  WriteEvalJson((root_ / "eval-plain" / "eval.json").string(), plain);
  EXPECT_EQ(ReadFileBytes((root_ / "eval-plain" / "eval.json").string()).find("\"conditions\""), std::string::npos);
  so.evals = {(root_ / "eval-plain" / "eval.json").string()};
  so.matrix = false;
  so.out_dir = (root_ / "summary-plain").string();
  EXPECT_EQ(ReadFileBytes(WriteSummary(so)).find("Success per condition"), std::string::npos);
  EXPECT_FALSE(fs::exists(root_ / "summary-plain" / "summary_conditions.json"));
}

TEST(Conditions, TallyCountsEveryConditionAFrameHad) {
  std::vector<FrameRecord> frames(5);
  for (FrameRecord& f : frames) f.has_truth = true;
  frames[0].conditions.defocus_px = 2;
  frames[0].truth_scale = 1.03;
  frames[1].conditions.tilt_deg = 0.99;  // below the threshold: clean
  frames[2].truth_scale = 0.985;         // 1.5%: clean
  frames[3].conditions.occluder_fraction = 0.1;
  frames[3].conditions.shadow = 0.5;
  std::vector<const FrameRecord*> ptrs;
  for (const FrameRecord& f : frames) ptrs.push_back(&f);
  ptrs.push_back(nullptr);  // a query with no frame record: clean
  const std::vector<bool> correct = {true, false, true, false, true, true};
  const std::vector<bool> pass = {true, true, true, false, false, true};
  std::map<std::string, ConditionSuccess> t;
  for (const ConditionSuccess& c : TallyConditions(ptrs, correct, pass)) t[c.name] = c;
  EXPECT_EQ(t["clean"].frames, 4u);  // frames 1, 2, 4 and the unknown one
  EXPECT_EQ(t["clean"].correct, 3u);
  EXPECT_EQ(t["clean"].protocol_pass, 3u);
  EXPECT_DOUBLE_EQ(t["clean"].success_rate(), 0.75);
  EXPECT_EQ(t["defocus"].frames, 1u);
  EXPECT_EQ(t["height"].frames, 1u);
  EXPECT_EQ(t["height"].correct, 1u);
  EXPECT_EQ(t["occluders"].frames, 1u);
  EXPECT_EQ(t["occluders"].correct, 0u);
  EXPECT_EQ(t["shadow"].frames, 1u);
  EXPECT_EQ(t["tilt"].frames, 0u);
  EXPECT_DOUBLE_EQ(t["tilt"].success_rate(), 0.0);
}

TEST(Coherence, FlagsAJumpBetweenAgreeingNeighbours) {
  std::vector<std::optional<Rigid2>> poses;
  for (int i = 0; i < 10; ++i) poses.push_back(Rigid2(0.1, 200.0 * i, 50.0));
  poses[5] = Rigid2(0.1, 5000, 4000);
  poses[7] = std::nullopt;
  const std::vector<Coherence> c = CheckCoherence(poses, Eigen::Vector2d(320, 256), CoherenceOptions());
  EXPECT_EQ(c[5], Coherence::kJump);
  EXPECT_EQ(c[4], Coherence::kCoherent);
  EXPECT_EQ(c[6], Coherence::kCoherent);
  EXPECT_EQ(c[7], Coherence::kUnknown);
  EXPECT_EQ(c[8], Coherence::kCoherent);
  int jumps = 0;
  for (Coherence x : c) jumps += x == Coherence::kJump;
  EXPECT_EQ(jumps, 1);
}

TEST(Results, ReadsLocateCsvByColumnName) {
  const std::string path = (fs::temp_directory_path() / ("mgps_results_" + std::to_string(::getpid()) + ".csv")).string();
  {
    std::ofstream out(path);
    out << "image,localized,x_px,y_px,theta,extra,reason,t_total_ms\n"
        << "\"a,b.png\",1,10.5,-3,0.25,x,,12.5\n"
        << "c.png,0,,,,y,too few inliers,9\n";
  }
  const std::vector<ResultRow> r = ReadResultsCsv(path);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0].image, "a,b.png");
  EXPECT_TRUE(r[0].locate.localized);
  EXPECT_DOUBLE_EQ(r[0].locate.map_from_frame.t.x(), 10.5);
  EXPECT_DOUBLE_EQ(r[0].locate.timings.total, 12.5e-3);
  EXPECT_FALSE(r[1].locate.localized);
  EXPECT_EQ(r[1].locate.reason, "too few inliers");
  {
    std::ofstream out(path);
    out << "image,x_px\nq.png,1\n";
  }
  EXPECT_THROW(ReadResultsCsv(path), std::runtime_error);
  fs::remove(path);
}

// results.csv: columns by name (a reordered header is read right), required columns, and values
// no locate run writes refused with the file and line.
TEST(Results, RefusesMissingColumnsAndHostileValuesWithTheLine) {
  const std::string path = (fs::temp_directory_path() / ("mgps_results_bad_" + std::to_string(::getpid()) + ".csv")).string();
  {
    std::ofstream out(path);
    out << "y_px,theta,localized,image,x_px,inliers\n" << "-3,0.25,1,q.png,10.5,12\n";
  }
  const std::vector<ResultRow> r = ReadResultsCsv(path);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(r[0].image, "q.png");
  EXPECT_DOUBLE_EQ(r[0].locate.map_from_frame.t.x(), 10.5);
  EXPECT_DOUBLE_EQ(r[0].locate.map_from_frame.t.y(), -3.0);
  EXPECT_DOUBLE_EQ(r[0].locate.map_from_frame.theta, 0.25);
  EXPECT_EQ(r[0].locate.inliers, 12);
  const std::string header = "image,localized,x_px,y_px,theta,t_total_ms\n";
  const std::string good = "a.png,1,1,2,0.1,5\n";
  ::mgps::testing::ExpectEachRejected({
      {"image,localized,x_px,theta\na.png,1,1,0.1\n", "no column 'y_px'"},
      {header + good + "b.png,1,nan,2,0.1,5\n", ":3"},
      {header + good + "b.png,1,1,2,inf,5\n", "non-finite"},
      {header + good + "b.png,1,1e8,2,0.1,5\n", "beyond"},
      {header + good + "b.png,2,1,2,0.1,5\n", "localized"},
      {header + good + "b.png,1,1,2,0.1,-5\n", "negative time"},
      {header + good + "b.png,1,1,2,0.1\n", "expected 6 fields"},
  }, path, [&] { ReadResultsCsv(path); });
  // A query that was not localized may leave its pose empty.
  { std::ofstream(path) << header << "b.png,0,,,,5\n"; }
  EXPECT_FALSE(ReadResultsCsv(path)[0].locate.localized);
  fs::remove(path);
}

TEST(Outputs, EvalAndReportRefuseToWriteOverAnInput) {
  const fs::path dir = ::mgps::testing::FreshTempDir("eval_outputs");
  // eval --results DIR/eval.csv --out DIR: eval.csv would replace the results it reads.
  const std::string results = (dir / "eval.csv").string();
  WriteFileAtomic(results, "image,localized,x_px,y_px,theta\nq.png,0,,,\n");
  EvalStageOptions e;
  e.results = results;
  e.capture = (dir / "db").string();
  e.work = (dir / "work").string();
  e.list = (dir / "q.test").string();
  e.out_dir = (dir / ".").string();
  try {
    RunEvalStage(e);
    ADD_FAILURE() << "eval wrote over its results";
  } catch (const UsageError& error) {
    EXPECT_NE(std::string(error.what()).find("is also an input"), std::string::npos) << error.what();
  }
  EXPECT_EQ(ReadFileBytes(results), "image,localized,x_px,y_px,theta\nq.png,0,,,\n");
  // report --summary with an earlier summary.json among its inputs, in the output folder.
  const std::string earlier = (dir / "summary.json").string();
  WriteFileAtomic(earlier, "{\"label\": \"a\"}\n");
  SummaryOptions s;
  s.evals = {earlier};
  s.out_dir = dir.string();
  EXPECT_THROW(WriteSummary(s), UsageError);
  EXPECT_EQ(ReadFileBytes(earlier), "{\"label\": \"a\"}\n");
  fs::remove_all(dir);
}

TEST(Results, EvalCsvQuotesNamesAndReasons) {
  // An image name with quotes and commas, a reason with a comma: eval.csv stays one row of the
  // header's width and reads back as written.
  EvalResult result;
  QueryEvaluation q;
  q.outcome.image = "odd \"name\", 1.png";
  q.outcome.locate.localized = true;
  q.outcome.locate.map_from_frame = Rigid2(0.1, 5, 6);
  ProtocolVerdict v;
  v.reason = "translation, then rotation";
  v.map_image = 3;
  q.protocol = v;
  result.queries.push_back(q);
  const fs::path dir = ::mgps::testing::FreshTempDir("evalcsv");
  const std::string path = (dir / "eval.csv").string();
  WriteEvalCsv(path, result);
  const CsvTable table = CsvTable::Read(path);
  ASSERT_EQ(table.rows().size(), 1u);
  EXPECT_EQ(table.rows()[0].Text("image"), q.outcome.image);
  EXPECT_EQ(table.rows()[0].Text("protocol_reason"), v.reason);
  EXPECT_EQ(table.rows()[0].Text("map_image"), "3");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mgps
