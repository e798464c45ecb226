#include "tools/commands.h"

#include <filesystem>
#include <sstream>

#include "core/error.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "eval/eval_stage.h"
#include "eval/report.h"
#include "tools/command.h"

namespace mgps {
namespace fs = std::filesystem;

int EvalCommand(int argc, const char* const* argv) {
  EvalStageOptions o;
  ArgParser p("mgps eval --results RESULTS.csv [--db MAP.mgpsdb] (--capture DB --work WORK | --microgps DIR)\n"
              "                 (--test-capture TEST [--test-work TW] | --list SEQ.test) --out DIR",
              "Checks every localized query with the paper's protocol: the map image overlapping\n"
              "the predicted pose most is matched with ALL SIFT features of the query; the\n"
              "prediction fails with too few correspondences or when the fitted pose differs by\n"
              "more than --max-translation-px / --max-rotation-deg. Flags poses that jump against\n"
              "their neighbours in the sequence. With ground truth (synthetic test captures) also\n"
              "the true errors and a confusion matrix of the protocol against the truth.\n"
              "Writes DIR/eval.csv and DIR/eval.json.");
  p.AddRequired("results", &o.results, "locate results CSV");
  AddMapFlags(&p, &o);
  p.Add("test-capture", &o.test_capture, "query capture folder (truth when synthetic)");
  p.Add("test-work", &o.test_work, "query work folder with features/ (optional)");
  p.Add("list", &o.list, "or a .test list of the queries");
  p.AddRequired("out", &o.out_dir, "output folder");
  p.Add("label", &o.label, "name of this run in reports");
  p.Add("db", &o.db, "the .mgpsdb or sharded map manifest the results came from (its dims are recorded for reports)");
  p.Add("variant", &o.variant, "the experiment's variable, e.g. 'occluded 0.3' (for summaries)");
  p.Add("threads", &o.threads, "threads over queries (0 = all)");
  p.Add("max-translation-px", &o.protocol.thresholds.max_px, "protocol: translation threshold, px");
  p.Add("max-rotation-deg", &o.protocol.thresholds.max_deg, "protocol: rotation threshold, degrees");
  p.Add("min-correspondences", &o.protocol.min_correspondences, "protocol: fewest inliers of the check");
  p.Add("jump-factor", &o.coherence.jump_factor, "coherence: jump = this many median steps");
  p.Add("min-jump-px", &o.coherence.min_jump_px, "coherence: smallest jump, px");
  if (!ParseStageFlags(&p, argc, argv, o, "eval")) return 0;
  LogHeading("eval " + o.results);
  const EvalResult r = RunEvalStage(o, ConsoleProgress());
  const std::string json = EvalDir(o.out_dir).Json();
  const EvalSummary& s = r.summary;
  std::string line = "eval: " + s.label + ": " + std::to_string(s.protocol_pass) + "/" +
                     std::to_string(s.queries) + " pass the protocol (" + FormatPercent(s.protocol_pass, s.queries, 2) +
                     "), " + std::to_string(s.localized) + " localized, " + std::to_string(s.jumps) + " jumps";
  if (s.has_truth) {
    line += "; truth: " + std::to_string(s.truly_correct) + " correct (" + FormatPercent(s.truly_correct, s.queries, 2) +
            "), " + std::to_string(s.wrong_localized) + " wrong but localized, protocol/truth agree on " +
            std::to_string(s.pass_correct + s.fail_wrong) + "/" + std::to_string(s.localized);
  }
  if (!s.conditions.empty()) {
    line += "; per condition (correct/frames):";
    for (const ConditionSuccess& c : s.conditions)
      line += " " + c.name + " " + std::to_string(c.correct) + "/" + std::to_string(c.frames);
  }
  LogSummary(line + " -> " + json);
  return 0;
}

int ReportCommand(int argc, const char* const* argv) {
  ReportOptions o;
  std::string summary;
  ArgParser p("mgps report --eval EVAL_DIR --out REPORT_DIR [options]\n"
              "       mgps report --summary EVAL1.json,EVAL2.json,... --out DIR\n"
              "       mgps report --simulation SIM_DIR --out DIR",
              "Writes report.md, a self-contained report.html and report.json with figures: the\n"
              "query poses over the map mosaic, the error distribution, success along the\n"
              "sequence, time per step, and a voting heat map (--heatmap). With --summary, one table\n"
              "across runs in the layout of the paper's Table 1 (summary.md/.html/.json). With\n"
              "--simulation, the report of a mgps simulate-path run: its trajectories over the\n"
              "ground, the cross-track error over time, and a table of both runs.");
  p.Add("eval", &o.eval_dir, "folder of eval.csv and eval.json (mgps eval --out)");
  p.AddRequired("out", &o.out_dir, "output folder");
  p.Add("capture", &o.capture, "map capture (default: as recorded by eval)");
  p.Add("work", &o.work, "map work folder (default: as recorded by eval)");
  p.Add("poses", &o.poses, "map poses (default: as recorded by eval)");
  p.Add("heatmap", &o.heatmap, "a voting heat map PNG to include");
  p.Add("title", &o.title, "report title");
  p.Add("poses-figure-px", &o.poses_figure_px, "width of the poses figure, px");
  p.Add("gnuplot", &o.gnuplot, "gnuplot program");
  p.Add("summary", &summary, "comma-separated eval.json files: write the cross-run table instead");
  bool matrix = false;
  p.Add("matrix", &matrix, "with --summary: rows = labels, columns = variants (success rate)");
  std::string simulation;
  p.Add("simulation", &simulation, "the output folder of mgps simulate-path: write its report instead");
  if (!p.Parse(argc, argv)) return 0;
  if (!simulation.empty()) {
    SimulationReportOptions s;
    s.sim_dir = simulation;
    s.out_dir = o.out_dir;
    s.title = o.title;
    LogSummary("report: open " + WriteSimulationReport(s));
    return 0;
  }
  if (!summary.empty()) {
    SummaryOptions s;
    s.evals = SplitCommaList(summary);
    s.out_dir = o.out_dir;
    s.matrix = matrix;
    if (!o.title.empty()) s.title = o.title;
    LogSummary("report: " + WriteSummary(s));
    return 0;
  }
  if (o.eval_dir.empty()) throw UsageError("report: --eval (or --summary, or --simulation) is required");
  LogHeading("report " + o.eval_dir);
  const std::string html = WriteReport(o);
  LogSummary("report: open " + html);
  return 0;
}

}  // namespace mgps
