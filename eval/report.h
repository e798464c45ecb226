// Reports of an evaluation (`mgps report`): report.md, a self-contained report.html and
// report.json per run, with figures a person would rather look at than read:
//   poses.png      the query poses over the map mosaic (green: pass, red: fail; grey: map frames)
//   errors.png     the distribution of position errors (truth when known, else the protocol's)
//   sequence.png   success along the sequence, with a running success rate
//   timing.png     time per localization step
//   heatmap.png    the voting heat map of one query (from `mgps locate --debug-dir`)
// Charts are drawn by gnuplot (Debian's gnuplot-nox); the mosaic by stitching's renderer.
//
// A path-following run of `mgps simulate-path` (`mgps report --simulation`) gets its own report:
// its figure and a table of both runs.
//
// A summary across runs (`mgps report --summary`) lays them out as the paper's Table 1: texture,
// frames, success with 8 and 16 dims, plus median error and time per query. Runs whose eval.json
// has a per-condition breakdown (hard-day test sessions, eval/conditions.h) add a second table,
// one row per run and one column per condition (also summary_conditions.json); a run's report
// shows its own breakdown.
#pragma once

#include <string>
#include <vector>

namespace mgps {

struct ReportOptions {
  // Folder with eval.csv and eval.json (`mgps eval --out`).
  std::string eval_dir;
  // Output folder (report.md, report.html, report.json, *.png).
  std::string out_dir;
  // The map for the poses figure: capture, work folder and poses ("truth" or poses.csv). Default:
  // what eval.json recorded.
  std::string capture;
  std::string work;
  std::string poses;
  // A voting heat map PNG to include (e.g. from `mgps locate --debug-dir`); empty = none.
  std::string heatmap;
  // Title (default: "mgps report: " + the run's label).
  std::string title;
  // Width of the poses figure, px.
  int poses_figure_px = 900;
  // The gnuplot program.
  std::string gnuplot = "gnuplot";

  bool Check() const;
};

// Writes the report; returns the path of report.html. Throws FileError for missing inputs and
// when gnuplot fails (with its message), UsageError when one of its outputs is an input.
std::string WriteReport(const ReportOptions& options);

struct SummaryOptions {
  // eval.json files (each names its label and descriptor dims).
  std::vector<std::string> evals;
  // Output folder (summary.md, summary.html, summary.json).
  std::string out_dir;
  // Title of the table.
  std::string title = "mgps: success per texture (layout of the paper's Table 1)";
  // Instead of Table 1: a matrix of protocol success rates, rows = labels, columns = variants
  // (the layout of the paper's Table 2; also the robustness sweeps).
  bool matrix = false;

  bool Check() const;
};

struct SimulationReportOptions {
  // Output folder of `mgps simulate-path` (summary.json, paths.png).
  std::string sim_dir;
  // Output folder (report.md, report.html, report.json, paths.png).
  std::string out_dir;
  // Title (default: "mgps simulate-path: " + the path, its length and ground).
  std::string title;

  bool Check() const;
};

// The report of a path-following run: the trajectories over the ground and the cross-track
// error over time (simulate-path's paths.png), and a table of both runs (on fixes and
// odometry, on odometry alone) with the frames by mode and the fix error. Returns the path of
// report.html. Throws FileError for a missing or malformed input, UsageError when one of its
// outputs is one of its inputs.
std::string WriteSimulationReport(const SimulationReportOptions& options);

// Writes the cross-run summary (summary.md/.html/.json, and summary_conditions.json when a run
// has conditions); returns the path of summary.md. Throws UsageError when one of those outputs
// is one of the eval.json inputs (e.g. an earlier summary.json).
std::string WriteSummary(const SummaryOptions& options);

}  // namespace mgps
