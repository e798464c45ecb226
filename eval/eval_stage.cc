#include "eval/eval_stage.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/log.h"
#include "core/image_io.h"
#include "core/parallel.h"
#include "datasets/capture.h"
#include "datasets/feature_stage.h"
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
  if (!(truth_translation_px > 0 && truth_rotation_deg > 0)) return fail("truth thresholds must be positive");
  return protocol.Check() && coherence.Check() && sift.Check();
}

namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return -1;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

struct QuerySource {
  std::string image_path;
  std::string feature_path;  // empty when features must be extracted
  const FrameRecord* frame = nullptr;
};

}  // namespace

EvalResult RunEvalStage(const EvalStageOptions& o, const ProgressCallback& progress) {
  if (!o.Check()) throw UsageError("eval: invalid options (see message above)");
  for (const char* name : {"eval.csv", "eval.json"})
    RefuseOutputIsInput((fs::path(o.out_dir) / name).string(),
                        {o.results, o.list, o.poses == "truth" ? "" : o.poses}, "eval");
  EvalResult result;
  EvalSummary& s = result.summary;
  const std::vector<QueryOutcome> outcomes = ReadResultsCsv(o.results);

  // The map.
  std::unique_ptr<MapView> map;
  Capture map_capture;
  Rigid2 map_from_truth;  // identity when the map is in the truth's frame
  if (!o.capture.empty()) {
    map_capture = ReadCapture(o.capture);
    std::string poses = o.poses;
    if (poses.empty()) {
      poses = (fs::path(o.work) / "poses.csv").string();
      if (!fs::exists(poses))
        throw FileError(poses, "no map poses (run mgps link, or pass --poses truth for a synthetic capture)");
    }
    map = MapView::FromCapture(map_capture, o.work, poses);
    s.mm_per_px = map_capture.info.camera.mm_per_px;
    // A mapped map has its own origin: align it to the truth once (SE(2) over the map frames,
    // as the ATE does) so that query errors measure localization, not the map's gauge.
    if (poses != "truth" && map_capture.info.truth_source == "synthetic" && map_capture.HasTruth()) {
      std::map<FrameId, const FrameRecord*> by_id;
      for (const FrameRecord& f : map_capture.frames) by_id[f.index] = &f;
      std::vector<Sim2> estimate, truth;
      for (size_t k = 0; k < map->size(); ++k) {
        const FrameRecord* f = by_id.at(map->image(k).id);
        const MapView::Image& m = map->image(k);
        estimate.push_back(Sim2(m.scale, m.map_from_frame.theta, m.map_from_frame.t));
        truth.push_back(Sim2(f->truth_scale, f->truth_map_from_frame.theta, f->truth_map_from_frame.t));
      }
      if (estimate.size() >= 2) {
        const AteResult ate = ComputeAte(estimate, truth,
                                         Eigen::Vector2d(0.5 * (map->width() - 1), 0.5 * (map->height() - 1)));
        map_from_truth = ate.truth_from_estimate.Inverse();
        s.map_ate_rmse_px = ate.rmse_px;
      }
    }
  } else {
    map = MapView::FromMicroGps(o.microgps, o.sift);
  }
  s.frame_width = map->width();
  s.frame_height = map->height();

  // The queries, in the order of the results.
  Capture test;
  CameraModel query_camera = CameraModel::Nominal(map->width(), map->height(), s.mm_per_px, 260.0);
  std::vector<QuerySource> sources(outcomes.size());
  if (!o.test_capture.empty()) {
    test = ReadCapture(o.test_capture);
    query_camera = test.info.camera;
    std::map<std::string, const FrameRecord*> by_file;
    for (const FrameRecord& f : test.frames) by_file[f.file] = &f;
    for (size_t i = 0; i < outcomes.size(); ++i) {
      auto it = by_file.find(outcomes[i].image);
      if (it == by_file.end())
        throw FileError(o.results, "query '" + outcomes[i].image + "' is not a frame of " + o.test_capture);
      sources[i].frame = it->second;
      sources[i].image_path = test.ImagePath(*it->second);
      if (!o.test_work.empty()) {
        const std::string feat = FeaturePath(o.test_work, *it->second);
        if (fs::exists(feat)) sources[i].feature_path = feat;
      }
    }
    s.label = test.info.texture;
  } else {
    const fs::path dir = fs::path(o.list).parent_path();
    for (size_t i = 0; i < outcomes.size(); ++i) sources[i].image_path = (dir / outcomes[i].image).string();
    s.label = fs::path(o.list).stem().string();
  }
  if (!o.label.empty()) s.label = o.label;
  s.dims = o.dims;
  s.variant = o.variant;
  s.map_capture = o.capture.empty() ? "" : fs::absolute(o.capture).string();
  s.map_work = o.work.empty() ? "" : fs::absolute(o.work).string();
  s.map_poses = o.poses.empty() || o.poses == "truth" ? o.poses : fs::absolute(o.poses).string();
  s.map_microgps = o.microgps.empty() ? "" : fs::absolute(o.microgps).string();

  const Eigen::Vector2d centre(0.5 * (map->width() - 1), 0.5 * (map->height() - 1));
  result.queries.resize(outcomes.size());
  std::atomic<size_t> done{0};
  const int cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);
  try {
    ParallelFor(outcomes.size(), o.threads, [&](size_t i) {
      QueryEvaluation& q = result.queries[i];
      q.outcome = outcomes[i];
      if (q.outcome.localized) {
        const FeatureSet features = sources[i].feature_path.empty()
                                        ? ExtractFrameFeatures(sources[i].image_path, query_camera, o.sift)
                                        : ReadFeatures(sources[i].feature_path);
        q.protocol = VerifyPrediction(features, q.outcome.map_from_frame, *map, o.protocol);
      }
      const FrameRecord* f = sources[i].frame;
      if (f && f->has_truth && test.info.truth_source == "synthetic") {
        q.has_truth = true;
        // The truth in the map's frame; it may carry a scale (camera height): compare at the
        // frame centre.
        const Sim2 truth = Sim2(map_from_truth) *
                           Sim2(f->truth_scale, f->truth_map_from_frame.theta, f->truth_map_from_frame.t);
        q.truth_map_from_frame = truth.ToRigid();
        if (q.outcome.localized) {
          q.error_px = (q.outcome.map_from_frame * centre - truth * centre).norm();
          q.error_deg = AngleDistance(q.outcome.map_from_frame.theta, truth.theta) * 180.0 / M_PI;
          q.truly_correct = q.error_px <= o.truth_translation_px && q.error_deg <= o.truth_rotation_deg;
        }
      }
      const size_t d = ++done;
      if (progress) progress(d, outcomes.size());
    });
  } catch (...) {
    cv::setNumThreads(cv_threads);
    throw;
  }
  cv::setNumThreads(cv_threads);

  std::vector<std::optional<Rigid2>> sequence;
  for (const QueryEvaluation& q : result.queries)
    sequence.push_back(q.outcome.localized ? std::optional<Rigid2>(q.outcome.map_from_frame) : std::nullopt);
  const std::vector<Coherence> coherence = CheckCoherence(sequence, centre, o.coherence);

  std::vector<double> errors_px, errors_deg;
  s.queries = result.queries.size();
  for (size_t i = 0; i < result.queries.size(); ++i) {
    QueryEvaluation& q = result.queries[i];
    q.coherence = coherence[i];
    s.jumps += q.coherence == Coherence::kJump;
    const StepTimes& t = q.outcome.times_ms;
    s.mean_times_ms.features += t.features / s.queries;
    s.mean_times_ms.projection += t.projection / s.queries;
    s.mean_times_ms.search += t.search / s.queries;
    s.mean_times_ms.voting += t.voting / s.queries;
    s.mean_times_ms.ransac += t.ransac / s.queries;
    s.mean_times_ms.total += t.total / s.queries;
    if (q.has_truth) s.has_truth = true;
    if (!q.outcome.localized) continue;
    ++s.localized;
    const bool pass = q.protocol && q.protocol->pass;
    s.protocol_pass += pass;
    if (!q.has_truth) continue;
    if (q.truly_correct) {
      ++s.truly_correct;
      errors_px.push_back(q.error_px);
      errors_deg.push_back(q.error_deg);
    } else {
      ++s.wrong_localized;
    }
    (pass ? (q.truly_correct ? s.pass_correct : s.pass_wrong)
          : (q.truly_correct ? s.fail_correct : s.fail_wrong))++;
  }
  s.median_error_px = Median(errors_px);
  s.median_error_deg = Median(errors_deg);

  bool conditions = false;
  for (const QuerySource& q : sources) conditions |= q.frame && q.frame->conditions.Any();
  if (conditions) {
    std::vector<const FrameRecord*> frames;
    std::vector<bool> correct, pass;
    for (size_t i = 0; i < result.queries.size(); ++i) {
      const QueryEvaluation& q = result.queries[i];
      const bool passed = q.protocol && q.protocol->pass;
      frames.push_back(sources[i].frame);
      pass.push_back(passed);
      correct.push_back(s.has_truth ? q.truly_correct : passed);
    }
    s.conditions = TallyConditions(frames, correct, pass);
  }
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
    csv << CsvQuote(q.outcome.image, true) << "," << (q.outcome.localized ? 1 : 0) << ",";
    if (q.outcome.localized) {
      csv << FormatFixed(q.outcome.map_from_frame.t.x(), 3) << "," << FormatFixed(q.outcome.map_from_frame.t.y(), 3) << ","
          << FormatFixed(q.outcome.map_from_frame.theta, 6) << ",";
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
      if (q.outcome.localized) {
        csv << FormatFixed(q.error_px, 3) << "," << FormatFixed(q.error_deg, 4) << "," << (q.truly_correct ? 1 : 0);
      } else {
        csv << ",,0";
      }
    } else {
      csv << ",,,,,";
    }
    csv << "," << FormatFixed(q.outcome.times_ms.total, 2) << "\n";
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
  const StepTimes& t = s.mean_times_ms;
  j["mean_times_ms"] = {{"features", t.features}, {"projection", t.projection}, {"search", t.search},
                        {"voting", t.voting},     {"ransac", t.ransac},         {"total", t.total}};
  WriteFileAtomic(path, j.dump(2) + "\n");
}

}  // namespace mgps
