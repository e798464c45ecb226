#include "eval/eval_stage.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/log.h"
#include "core/image_io.h"
#include "core/parallel.h"
#include "core/stats.h"
#include "database/map_database.h"
#include "database/shards.h"
#include "datasets/capture.h"
#include "datasets/work_dir.h"
#include "stitching/ate.h"

namespace mgps {
namespace fs = std::filesystem;

bool EvalStageOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "eval: " << what << "\n";
    return false;
  };
  if (results.empty()) return fail("--results is required");
  if (capture.empty() == microgps.empty()) return fail("give the map as --capture/--work or --microgps");
  if (!capture.empty() && work.empty()) return fail("--capture needs --work");
  if (test_capture.empty() == list.empty()) return fail("give the queries as --test-capture or --list");
  if (out_dir.empty()) return fail("--out is required");
  if (!truth.Check()) return fail("truth thresholds must be positive");
  return protocol.Check() && coherence.Check() && sift.Check();
}

namespace {

struct QuerySource {
  std::string image_path;
  std::string feature_path;  // empty when features must be extracted
  const FrameRecord* frame = nullptr;
};

// The map the results are checked against, and how it sits in the truth's frame.
struct EvalMap {
  std::unique_ptr<MapView> view;
  Capture capture;
  // Identity when the map is in the truth's frame.
  Rigid2 map_from_truth;
};

// A mapped map has its own origin: align it to the truth once (SE(2) over the map frames, as
// the ATE does) so that query errors measure localization, not the map's gauge.
void AlignToTruth(EvalMap* map, EvalSummary* s) {
  const std::unordered_map<FrameId, const FrameRecord*> by_id = map->capture.FramesById();
  std::vector<Sim2> estimate, truth;
  for (size_t k = 0; k < map->view->size(); ++k) {
    const MapView::Image& m = map->view->image(k);
    estimate.push_back(Sim2(m.scale, m.map_from_frame.theta, m.map_from_frame.t));
    truth.push_back(by_id.at(m.id)->TruthSimilarity());
  }
  if (estimate.size() < 2) return;
  const AteResult ate = ComputeAte(estimate, truth, FrameCentre(map->view->width(), map->view->height()));
  map->map_from_truth = ate.truth_from_estimate.Inverse();
  s->map_ate_rmse_px = ate.rmse_px;
}

EvalMap LoadMap(const EvalStageOptions& o, EvalSummary* s) {
  EvalMap map;
  if (o.capture.empty()) {
    map.view = MapView::FromMicroGps(o.microgps, o.sift);
    return map;
  }
  map.capture = ReadCapture(o.capture);
  const MapPosesSource poses = MapPosesSource::FromFlag(o.poses, o.work);
  map.view = MapView::FromCapture(map.capture, o.work, poses);
  s->mm_per_px = map.capture.info.camera.mm_per_px;
  if (!poses.truth && map.capture.info.truth_source == "synthetic" && map.capture.HasTruth()) AlignToTruth(&map, s);
  return map;
}

// Where each result's query is (in the order of the results), and the run's label.
std::vector<QuerySource> FindQueries(const EvalStageOptions& o, const std::vector<ResultRow>& outcomes,
                                     const Capture& test, EvalSummary* s) {
  std::vector<QuerySource> sources(outcomes.size());
  if (!o.test_capture.empty()) {
    std::map<std::string, const FrameRecord*> by_file;
    for (const FrameRecord& f : test.frames) by_file[f.file] = &f;
    for (size_t i = 0; i < outcomes.size(); ++i) {
      auto it = by_file.find(outcomes[i].image);
      if (it == by_file.end())
        throw FileError(o.results, "query '" + outcomes[i].image + "' is not a frame of " + o.test_capture);
      sources[i].frame = it->second;
      sources[i].image_path = test.ImagePath(*it->second);
      if (!o.test_work.empty()) {
        const std::string feat = WorkDir(o.test_work).Features(*it->second);
        if (fs::exists(feat)) sources[i].feature_path = feat;
      }
    }
    s->label = test.info.texture;
  } else {
    const fs::path dir = fs::path(o.list).parent_path();
    for (size_t i = 0; i < outcomes.size(); ++i) sources[i].image_path = (dir / outcomes[i].image).string();
    s->label = fs::path(o.list).stem().string();
  }
  if (!o.label.empty()) s->label = o.label;
  return sources;
}

// The run's metadata for the reports: where the map came from and the database's dims.
void Describe(const EvalStageOptions& o, EvalSummary* s) {
  s->dims = o.db.empty() ? 0 : IsShardManifest(o.db) ? ReadShardedMapHeader(o.db).dims : ReadMapDatabase(o.db).dims;
  s->variant = o.variant;
  s->map_capture = o.capture.empty() ? "" : fs::absolute(o.capture).string();
  s->map_work = o.work.empty() ? "" : fs::absolute(o.work).string();
  s->map_poses = o.poses.empty() || o.poses == "truth" ? o.poses : fs::absolute(o.poses).string();
  s->map_microgps = o.microgps.empty() ? "" : fs::absolute(o.microgps).string();
}

// The protocol's verdict and, with truth, the true error of every query (in parallel).
void CheckQueries(const EvalStageOptions& o, const EvalMap& map, const Capture& test, const CameraModel& query_camera,
                  const std::vector<ResultRow>& outcomes, const std::vector<QuerySource>& sources,
                  std::vector<QueryEvaluation>* queries, const ProgressCallback& progress) {
  const Eigen::Vector2d centre = FrameCentre(map.view->width(), map.view->height());
  queries->resize(outcomes.size());
  const SingleThreadedOpenCv cv_threads;
  ParallelForWithProgress(outcomes.size(), o.threads, progress, [&](size_t i) {
    QueryEvaluation& q = (*queries)[i];
    q.outcome = outcomes[i];
    const LocateResult& r = q.outcome.locate;
    if (r.localized) {
      const FeatureSet features = sources[i].feature_path.empty()
                                      ? ExtractFrameFeatures(sources[i].image_path, query_camera, o.sift)
                                      : ReadFeatures(sources[i].feature_path);
      q.protocol = VerifyPrediction(features, r.map_from_frame, *map.view, o.protocol);
    }
    const FrameRecord* f = sources[i].frame;
    if (f && f->has_truth && test.info.truth_source == "synthetic") {
      q.has_truth = true;
      // The truth in the map's frame; it may carry a scale (camera height): compare at the
      // frame centre.
      const Sim2 truth = Sim2(map.map_from_truth) * f->TruthSimilarity();
      q.truth_map_from_frame = truth.ToRigid();
      if (r.localized) {
        q.error = ComputePoseError(r.map_from_frame, truth, centre);
        q.truly_correct = o.truth.IsCorrect(q.error);
      }
    }
  });
}

// Counts, confusion of the protocol against the truth, medians and mean times.
void Summarize(std::vector<QueryEvaluation>* queries, const std::vector<Coherence>& coherence, EvalSummary* s) {
  std::vector<double> errors_px, errors_deg;
  s->queries = queries->size();
  for (size_t i = 0; i < queries->size(); ++i) {
    QueryEvaluation& q = (*queries)[i];
    q.coherence = coherence[i];
    s->jumps += q.coherence == Coherence::kJump;
    for (double LocateTimings::*step : kLocateSteps)
      s->mean_times.*step += q.outcome.locate.timings.*step / static_cast<double>(s->queries);
    if (q.has_truth) s->has_truth = true;
    if (!q.outcome.locate.localized) continue;
    ++s->localized;
    const bool pass = q.protocol && q.protocol->pass;
    s->protocol_pass += pass;
    if (!q.has_truth) continue;
    if (q.truly_correct) {
      ++s->truly_correct;
      errors_px.push_back(q.error.px);
      errors_deg.push_back(q.error.deg);
    } else {
      ++s->wrong_localized;
    }
    (pass ? (q.truly_correct ? s->pass_correct : s->pass_wrong)
          : (q.truly_correct ? s->fail_correct : s->fail_wrong))++;
  }
  s->median_error_px = UpperMedian(errors_px, -1);
  s->median_error_deg = UpperMedian(errors_deg, -1);
}

// Success per hard-day condition, when the test capture records conditions.
std::vector<ConditionSuccess> PerCondition(const std::vector<QueryEvaluation>& queries,
                                           const std::vector<QuerySource>& sources, bool has_truth) {
  bool conditions = false;
  for (const QuerySource& q : sources) conditions |= q.frame && q.frame->conditions.Any();
  if (!conditions) return {};
  std::vector<const FrameRecord*> frames;
  std::vector<bool> correct, pass;
  for (size_t i = 0; i < queries.size(); ++i) {
    const QueryEvaluation& q = queries[i];
    const bool passed = q.protocol && q.protocol->pass;
    frames.push_back(sources[i].frame);
    pass.push_back(passed);
    correct.push_back(has_truth ? q.truly_correct : passed);
  }
  return TallyConditions(frames, correct, pass);
}

}  // namespace

EvalResult RunEvalStage(const EvalStageOptions& o, const StageProgress& stage_progress) {
  const ProgressCallback progress = stage_progress.Loop("queries");
  if (!o.Check()) throw UsageError("eval: invalid options (see message above)");
  const EvalDir out(o.out_dir);
  for (const std::string& path : {out.Csv(), out.Json()})
    RefuseOutputIsInput(path, {o.results, o.list, MapPosesSource::FromFlag(o.poses, o.work).path, o.db}, "eval");
  EvalResult result;
  EvalSummary& s = result.summary;
  const std::vector<ResultRow> outcomes = ReadResultsCsv(o.results);
  const EvalMap map = LoadMap(o, &s);
  s.frame_width = map.view->width();
  s.frame_height = map.view->height();

  // The queries, in the order of the results.
  Capture test;
  CameraModel query_camera = CameraModel::Nominal(map.view->width(), map.view->height(), s.mm_per_px, 260.0);
  if (!o.test_capture.empty()) {
    test = ReadCapture(o.test_capture);
    query_camera = test.info.camera;
  }
  const std::vector<QuerySource> sources = FindQueries(o, outcomes, test, &s);
  Describe(o, &s);
  CheckQueries(o, map, test, query_camera, outcomes, sources, &result.queries, progress);

  std::vector<std::optional<Rigid2>> sequence;
  for (const QueryEvaluation& q : result.queries)
    sequence.push_back(q.outcome.locate.localized ? std::optional<Rigid2>(q.outcome.locate.map_from_frame)
                                                  : std::nullopt);
  const Eigen::Vector2d centre = FrameCentre(map.view->width(), map.view->height());
  Summarize(&result.queries, CheckCoherence(sequence, centre, o.coherence), &s);
  s.conditions = PerCondition(result.queries, sources, s.has_truth);
  fs::create_directories(o.out_dir);
  WriteEvalCsv(out.Csv(), result);
  WriteEvalJson(out.Json(), result);
  return result;
}

namespace {

const char* CoherenceName(Coherence c) {
  switch (c) {
    case Coherence::kCoherent: return "coherent";
    case Coherence::kJump: return "jump";
    default: return "";
  }
}

}  // namespace

void WriteEvalCsv(const std::string& path, const EvalResult& result) {
  std::ostringstream csv;
  csv << "image,localized,x_px,y_px,theta,protocol_pass,protocol_reason,map_image,overlap,"
         "correspondences,protocol_dt_px,protocol_dr_deg,coherence,truth_x_px,truth_y_px,"
         "truth_theta,error_px,error_deg,truly_correct,t_total_ms\n";
  for (const QueryEvaluation& q : result.queries) {
    const LocateResult& r = q.outcome.locate;
    csv << CsvQuote(q.outcome.image, true) << "," << (r.localized ? 1 : 0) << ",";
    if (r.localized) {
      csv << FormatFixed(r.map_from_frame.t.x(), 3) << "," << FormatFixed(r.map_from_frame.t.y(), 3) << ","
          << FormatFixed(r.map_from_frame.theta, 6) << ",";
    } else {
      csv << ",,,";
    }
    if (q.protocol) {
      const ProtocolVerdict& v = *q.protocol;
      csv << (v.pass ? 1 : 0) << "," << CsvQuote(v.reason) << "," << v.map_image << "," << FormatFixed(v.overlap, 3) << ","
          << v.correspondences << "," << FormatFixed(v.translation_px, 3) << "," << FormatFixed(v.rotation_deg, 4) << ",";
    } else {
      csv << "0,not localized,,,,,,";
    }
    csv << CoherenceName(q.coherence) << ",";
    if (q.has_truth) {
      csv << FormatFixed(q.truth_map_from_frame.t.x(), 3) << "," << FormatFixed(q.truth_map_from_frame.t.y(), 3) << ","
          << FormatFixed(q.truth_map_from_frame.theta, 6) << ",";
      if (r.localized) {
        csv << FormatFixed(q.error.px, 3) << "," << FormatFixed(q.error.deg, 4) << "," << (q.truly_correct ? 1 : 0);
      } else {
        csv << ",,0";
      }
    } else {
      csv << ",,,,,";
    }
    csv << "," << FormatFixed(r.timings.total * 1e3, 2) << "\n";
  }
  WriteFileAtomic(path, csv.str());
}

void WriteEvalJson(const std::string& path, const EvalResult& result) {
  const EvalSummary& s = result.summary;
  nlohmann::json j;
  j["label"] = s.label;
  j["dims"] = s.dims;
  j["variant"] = s.variant;
  j["map"] = {{"capture", s.map_capture}, {"work", s.map_work}, {"poses", s.map_poses},
              {"microgps", s.map_microgps}};
  j["queries"] = s.queries;
  j["localized"] = s.localized;
  j["protocol_pass"] = s.protocol_pass;
  j["success_rate"] = s.queries ? double(s.protocol_pass) / s.queries : 0.0;
  j["jumps"] = s.jumps;
  j["mm_per_px"] = s.mm_per_px;
  j["frame_width"] = s.frame_width;
  j["frame_height"] = s.frame_height;
  j["has_truth"] = s.has_truth;
  j["map_ate_rmse_px"] = s.map_ate_rmse_px;
  if (s.has_truth) {
    j["truth"] = {{"correct", s.truly_correct},
                  {"wrong_localized", s.wrong_localized},
                  {"success_rate", s.queries ? double(s.truly_correct) / s.queries : 0.0},
                  {"median_error_px", s.median_error_px},
                  {"median_error_mm", s.median_error_px * s.mm_per_px},
                  {"median_error_deg", s.median_error_deg}};
    j["confusion"] = {{"pass_correct", s.pass_correct},
                      {"pass_wrong", s.pass_wrong},
                      {"fail_correct", s.fail_correct},
                      {"fail_wrong", s.fail_wrong}};
  }
  if (!s.conditions.empty()) {
    // "correct" is truly correct with truth, else passing the protocol (conditions.h).
    nlohmann::json c = nlohmann::json::array();
    for (const ConditionSuccess& k : s.conditions)
      c.push_back({{"name", k.name},
                   {"title", k.title},
                   {"frames", k.frames},
                   {"correct", k.correct},
                   {"protocol_pass", k.protocol_pass},
                   {"success_rate", k.success_rate()}});
    j["conditions"] = c;
  }
  const LocateTimings& t = s.mean_times;
  j["mean_times_ms"] = {{"features", t.features * 1e3}, {"projection", t.projection * 1e3},
                        {"search", t.search * 1e3},     {"voting", t.voting * 1e3},
                        {"ransac", t.ransac * 1e3},     {"total", t.total * 1e3}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

}  // namespace mgps
