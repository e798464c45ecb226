// The `mgps eval` stage: every localized query checked with the paper's protocol, temporal
// coherence along the sequence, and, where the queries have ground truth, their true errors and
// how often the protocol's verdict agrees with the truth (a confusion matrix).
//
// Writes OUT_DIR/eval.csv (one row per query) and OUT_DIR/eval.json (the summary).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/progress.h"
#include "eval/coherence.h"
#include "eval/conditions.h"
#include "core/pose_error.h"
#include "database/results_file.h"
#include "eval/protocol.h"

namespace mgps {

struct EvalStageOptions {
  // `mgps locate` results CSV.
  std::string results;
  // The map: a capture with its work folder and poses ("truth", a poses.csv path, or empty =
  // WORK/poses.csv) ...
  std::string capture;
  std::string work;
  std::string poses;
  // ... or a Micro-GPS dataset root (database.txt).
  std::string microgps;
  // The queries: a test capture (truth, features in test_work/features when present) or a
  // .test list (paths relative to its folder).
  std::string test_capture;
  std::string test_work;
  std::string list;
  // Output folder of eval.csv and eval.json.
  std::string out_dir;
  // Label of this run in reports (default: the test capture's texture).
  std::string label;
  // The .mgpsdb that produced the results (optional): its descriptor dims are recorded for the
  // reports (0 = unknown without it).
  std::string db;
  // Free text naming the experiment's variable (e.g. "basis granite", "occluded 0.3"), for the
  // summary matrix of `mgps report --summary --matrix`.
  std::string variant;
  // Threads over queries (0 = all).
  int threads = 0;
  // Truth criterion of a correct pose (the paper's thresholds).
  CorrectPoseThresholds truth;
  ProtocolOptions protocol;
  CoherenceOptions coherence;
  SiftOptions sift;

  bool Check() const;
};

// Everything known about one query after evaluation.
struct QueryEvaluation {
  ResultRow outcome;
  // The protocol's verdict (only for localized queries).
  std::optional<ProtocolVerdict> protocol;
  Coherence coherence = Coherence::kUnknown;
  // Truth (when the query has it): error of the prediction and whether it is correct.
  bool has_truth = false;
  // The truth pose, in the map's frame (a mapped map is aligned to the truth first).
  Rigid2 truth_map_from_frame;
  PoseError error{-1, -1};
  bool truly_correct = false;
};

struct EvalSummary {
  std::string label;
  int dims = 0;
  std::string variant;
  // Where the map and queries came from (recorded in eval.json for `mgps report`).
  std::string map_capture, map_work, map_poses, map_microgps;
  size_t queries = 0;
  size_t localized = 0;
  size_t protocol_pass = 0;  // the paper's success count
  size_t jumps = 0;
  bool has_truth = false;
  size_t truly_correct = 0;
  size_t wrong_localized = 0;  // localized but truly wrong
  // Confusion of protocol verdict (rows) against truth (columns), over localized queries:
  // [pass][correct], [pass][wrong], [fail][correct], [fail][wrong].
  size_t pass_correct = 0, pass_wrong = 0, fail_correct = 0, fail_wrong = 0;
  double median_error_px = -1;  // of truly correct queries
  double median_error_deg = -1;
  double mm_per_px = 0.16;
  // ATE of the map against the truth after alignment (-1: the map is the truth's frame).
  double map_ate_rmse_px = -1;
  // Mean seconds per query and step (from the results).
  LocateTimings mean_times;
  int frame_width = 0, frame_height = 0;
  // Success per hard-day condition (conditions.h); empty unless the test capture's frames.csv
  // records conditions.
  std::vector<ConditionSuccess> conditions;
};

struct EvalResult {
  EvalSummary summary;
  std::vector<QueryEvaluation> queries;
};

// Evaluates the results and writes OUT/eval.csv and OUT/eval.json (EvalDir; progress: loop
// "queries"). Throws UsageError, before any work, when one of those outputs is an input
// (--results, --list, --poses, --db).
EvalResult RunEvalStage(const EvalStageOptions& options, const StageProgress& progress = {});

// The eval.csv and eval.json writers (RunEvalStage calls them).
void WriteEvalCsv(const std::string& path, const EvalResult& result);
void WriteEvalJson(const std::string& path, const EvalResult& result);

}  // namespace mgps
