#include "eval/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/log.h"
#include "core/image_io.h"
#include "core/options.h"
#include "core/pose_error.h"
#include "eval/conditions.h"
#include "eval/protocol.h"
#include "stitching/mosaic.h"

namespace mgps {
namespace fs = std::filesystem;
using nlohmann::json;

bool ReportOptions::Check() const {
  if (eval_dir.empty() || out_dir.empty()) return OptionError("report: --eval and --out are required");
  if (poses_figure_px < 100) return OptionError("report: poses-figure-px must be >= 100");
  return true;
}

bool SummaryOptions::Check() const {
  if (evals.empty() || out_dir.empty()) return OptionError("report --summary: give eval.json files and --out");
  return true;
}

namespace {

// One row of eval.csv, as the report needs it.
struct Row {
  std::string image;
  bool localized = false;
  Rigid2 pose;
  bool pass = false;
  std::string reason;
  bool has_truth = false;
  Rigid2 truth;
  double error_px = -1;
  double protocol_dt_px = -1;
  bool truly_correct = false;
  bool jump = false;
};

std::vector<Row> ReadEvalRows(const std::string& path) {
  if (!fs::exists(path)) throw FileError(path, "no such file (run mgps eval first)");
  const CsvTable table = CsvTable::Read(path);
  table.Require({"image", "localized", "x_px", "protocol_pass", "error_px"}, "not an eval.csv");
  std::vector<Row> rows;
  for (const CsvRow& c : table.rows()) {
    auto num = [&](const char* name) { return c.Number(name, std::nan("")); };
    Row r;
    r.image = c.Text("image");
    r.localized = c.Integer("localized", 0, 1) == 1;
    if (r.localized) r.pose = Rigid2(c.Number("theta"), c.Coordinate("x_px"), c.Coordinate("y_px"));
    r.pass = c.Integer("protocol_pass", 0, 1, 0) == 1;
    r.reason = c.Text("protocol_reason");
    if (!c.Empty("truth_x_px")) {
      r.has_truth = true;
      r.truth = Rigid2(c.Number("truth_theta"), c.Coordinate("truth_x_px"), c.Coordinate("truth_y_px"));
    }
    r.error_px = num("error_px");
    r.protocol_dt_px = num("protocol_dt_px");
    r.truly_correct = c.Integer("truly_correct", 0, 1, 0) == 1;
    r.jump = c.Text("coherence") == "jump";
    rows.push_back(r);
  }
  return rows;
}

json ReadJson(const std::string& path) {
  try {
    return json::parse(ReadFileBytes(path));
  } catch (const json::exception& e) {
    throw FileError(path, std::string("malformed JSON: ") + e.what());
  }
}

std::string Percent(double fraction) { return FormatPercent(fraction, 1, 2); }

// Runs a gnuplot script; the data files sit beside it.
void RunGnuplot(const std::string& gnuplot, const std::string& script_path, const std::string& script) {
  WriteFileAtomic(script_path, script);
  const std::string log = script_path + ".log";
  const std::string cmd = gnuplot + " '" + script_path + "' > '" + log + "' 2>&1";
  if (std::system(cmd.c_str()) != 0) {
    std::string why;
    try {
      why = ReadFileBytes(log);
    } catch (const std::exception&) {
    }
    throw FileError(script_path, "gnuplot failed (is gnuplot installed?): " + why);
  }
  fs::remove(log);
}

const char* kPlotHead =
    "set terminal pngcairo size 900,420 font 'Sans,11'\n"
    "set grid ytics lc rgb '#dddddd'\nset border 3\nset tics nomirror\n";

// The poses figure: the map mosaic (or the frame outlines when no mosaic can be rendered), the
// query footprints coloured by verdict.
cv::Mat PosesFigure(const std::vector<Row>& rows, const Capture& capture,
                    const std::vector<MapView::Image>& map_images, int width_px) {
  const CameraModel& cam = capture.info.camera;
  std::vector<MosaicFrame> frames;
  for (size_t k = 0; k < map_images.size(); ++k) {
    const FrameRecord* f = nullptr;
    for (const FrameRecord& r : capture.frames)
      if (r.index == map_images[k].id) f = &r;
    if (f) frames.push_back({f->index, capture.ImagePath(*f), Sim2(map_images[k].map_from_frame)});
  }
  MosaicOptions mo;
  mo.threads = 0;
  const MosaicRenderer renderer(cam, frames, mo);
  const double scale = static_cast<double>(width_px) / renderer.width();
  const cv::Rect rect(0, 0, width_px, std::max(1, static_cast<int>(renderer.height() * scale)));
  cv::Mat gray = renderer.Render(scale, rect);
  cv::Mat fig;
  cv::cvtColor(gray, fig, cv::COLOR_GRAY2BGR);
  fig = fig * 0.75;  // dim the ground so the overlays read
  auto to_px = [&](const Eigen::Vector2d& m) {
    return cv::Point2d((m.x() - renderer.x0() + 0.5) * scale - 0.5, (m.y() - renderer.y0() + 0.5) * scale - 0.5);
  };
  auto outline = [&](const Rigid2& pose, const cv::Scalar& colour, int thickness) {
    const Eigen::Vector2d corners[4] = {{0, 0}, {cam.width - 1.0, 0}, {cam.width - 1.0, cam.height - 1.0}, {0, cam.height - 1.0}};
    std::vector<cv::Point> poly;
    for (const auto& c : corners) poly.push_back(to_px(pose * c));
    cv::polylines(fig, poly, true, colour, thickness, cv::LINE_AA);
    // A tick from the centre along the frame's x axis shows the heading.
    const Eigen::Vector2d centre = FrameCentre(cam.width, cam.height);
    cv::line(fig, to_px(pose * centre), to_px(pose * (centre + Eigen::Vector2d(0.3 * cam.width, 0))), colour,
             thickness, cv::LINE_AA);
  };
  for (const MapView::Image& m : map_images) outline(m.map_from_frame, cv::Scalar(120, 120, 120), 1);
  for (const Row& r : rows) {
    if (r.localized) {
      outline(r.pose, r.pass ? cv::Scalar(60, 200, 60) : cv::Scalar(40, 40, 230), 2);
    } else if (r.has_truth) {
      outline(r.truth, cv::Scalar(40, 40, 230), 1);  // where a missed query really was
    }
  }
  return fig;
}

std::string Base64(const std::string& bytes) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const uint32_t v = (uint8_t(bytes[i]) << 16) | (uint8_t(bytes[i + 1]) << 8) | uint8_t(bytes[i + 2]);
    out += t[v >> 18];
    out += t[(v >> 12) & 63];
    out += t[(v >> 6) & 63];
    out += t[v & 63];
  }
  if (i + 1 == bytes.size()) {
    const uint32_t v = uint8_t(bytes[i]) << 16;
    out += t[v >> 18];
    out += t[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == bytes.size()) {
    const uint32_t v = (uint8_t(bytes[i]) << 16) | (uint8_t(bytes[i + 1]) << 8);
    out += t[v >> 18];
    out += t[(v >> 12) & 63];
    out += t[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

std::string HtmlEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else o += c;
  }
  return o;
}

// A markdown table to HTML (rows of cells; the first is the header).
std::string HtmlTable(const std::vector<std::vector<std::string>>& rows) {
  std::string h = "<table>\n";
  for (size_t r = 0; r < rows.size(); ++r) {
    h += "<tr>";
    for (const std::string& c : rows[r]) h += (r == 0 ? "<th>" : "<td>") + HtmlEscape(c) + (r == 0 ? "</th>" : "</td>");
    h += "</tr>\n";
  }
  return h + "</table>\n";
}

std::string MarkdownTable(const std::vector<std::vector<std::string>>& rows) {
  std::string m;
  for (size_t r = 0; r < rows.size(); ++r) {
    m += "|";
    for (const std::string& c : rows[r]) m += " " + c + " |";
    m += "\n";
    if (r == 0) {
      m += "|";
      for (size_t k = 0; k < rows[r].size(); ++k) m += " --- |";
      m += "\n";
    }
  }
  return m;
}

const char* kConditionNote =
    "success = correct against the truth (or passing the protocol without truth); a frame "
    "counts under every condition it had: height = camera height 2% or more off nominal, tilt = "
    "1 deg or more, clean = none of the others";

// Rows = runs with per-condition success in eval.json, columns = conditions, cells =
// "success (frames)". Only the header when no run has conditions.
std::vector<std::vector<std::string>> ConditionTable(const std::vector<std::string>& evals) {
  std::vector<std::vector<std::string>> rows(1);
  rows[0].push_back("run");
  for (const auto& [name, title] : ConditionNames()) rows[0].push_back(title);
  for (const std::string& path : evals) {
    const json j = ReadJson(path);
    if (!j.contains("conditions")) continue;
    std::string run = j.value("label", std::string("?"));
    if (j.value("dims", 0) > 0) run += ", " + std::to_string(j.value("dims", 0)) + " dims";
    if (!j.value("variant", std::string()).empty()) run += ", " + j.value("variant", std::string());
    std::vector<std::string> row = {run};
    for (const auto& [name, title] : ConditionNames()) {
      std::string cell = "-";
      for (const json& c : j["conditions"]) {
        if (c.value("name", std::string()) != name) continue;
        const size_t frames = c.value("frames", size_t(0));
        cell = (frames ? Percent(c.value("success_rate", 0.0)) : std::string("-")) + " (" + std::to_string(frames) + ")";
      }
      row.push_back(cell);
    }
    rows.push_back(row);
  }
  return rows;
}

// Appends the per-condition table of the runs that have one to a summary's markdown and HTML
// (before </body>), and writes it as summary_conditions.json.
void AppendConditionTable(const SummaryOptions& o, std::string* md, std::string* html) {
  const std::vector<std::vector<std::string>> rows = ConditionTable(o.evals);
  if (rows.size() < 2) return;
  const std::string title = "Success per condition";
  const std::string note = std::string("Cells: success (frames); ") + kConditionNote + ".";
  *md += "\n## " + title + "\n\n" + MarkdownTable(rows) + "\n" + note + "\n";
  const size_t end = html->rfind("</body>");
  html->insert(end == std::string::npos ? html->size() : end,
               "<h2>" + title + "</h2>\n" + HtmlTable(rows) + "<p>" + HtmlEscape(note) + "</p>\n");
  json j = json::array();
  for (size_t r = 1; r < rows.size(); ++r) {
    json row;
    for (size_t c = 0; c < rows[0].size(); ++c) row[rows[0][c]] = rows[r][c];
    j.push_back(row);
  }
  WriteFileAtomic((fs::path(o.out_dir) / "summary_conditions.json").string(), j.dump(2) + "\n");
}

const char* kHtmlStyle =
    "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 10px;"
    "text-align:right}th{background:#f3f3f3}img{max-width:100%;border:1px solid #ddd}"
    "figcaption{color:#555;font-size:90%;margin-bottom:1.5em}</style>\n";

}  // namespace

std::string WriteReport(const ReportOptions& o) {
  if (!o.Check()) throw UsageError("report: invalid options (see message above)");
  const EvalDir eval(o.eval_dir);
  const json summary = ReadJson(eval.Json());
  {
    std::string poses = o.poses;
    if (poses.empty() && summary.contains("map")) poses = summary["map"].value("poses", std::string());
    const std::vector<std::string> inputs = {eval.Json(), eval.Csv(), o.heatmap,
                                             MapPosesSource::FromFlag(poses, "").path};
    for (const char* name : {"report.md", "report.html", "report.json", "poses.png", "errors.dat", "errors.gp",
                             "errors.png", "sequence.dat", "sequence.gp", "sequence.png", "timing.dat", "timing.gp",
                             "timing.png", "heatmap.png"})
      RefuseOutputIsInput((fs::path(o.out_dir) / name).string(), inputs, "report");
  }
  const std::vector<Row> rows = ReadEvalRows(eval.Csv());
  fs::create_directories(o.out_dir);
  const fs::path out(o.out_dir);
  const std::string label = summary.value("label", std::string("run"));
  const std::string title = o.title.empty() ? "mgps report: " + label : o.title;
  const double mm_per_px = summary.value("mm_per_px", 0.16);
  const size_t n = rows.size();

  struct Figure {
    std::string file, caption;
  };
  std::vector<Figure> figures;

  // Poses over the mosaic.
  const std::string capture = !o.capture.empty() ? o.capture : summary["map"].value("capture", std::string());
  const std::string work = !o.work.empty() ? o.work : summary["map"].value("work", std::string());
  const std::string poses = !o.poses.empty() ? o.poses : summary["map"].value("poses", std::string());
  if (!capture.empty() && !work.empty()) {
    const Capture map_capture = ReadCapture(capture);
    const std::unique_ptr<MapView> map =
        MapView::FromCapture(map_capture, work, MapPosesSource::FromFlag(poses, work));
    std::vector<MapView::Image> images;
    for (size_t k = 0; k < map->size(); ++k) images.push_back(map->image(k));
    WriteImage((out / "poses.png").string(), PosesFigure(rows, map_capture, images, o.poses_figure_px));
    figures.push_back({"poses.png",
                       "Query poses over the map mosaic: green passed the protocol, red failed (thin red: "
                       "where a query that was not localized really was); grey: map frames."});
  }

  // Errors, sequence and timing charts.
  {
    std::ostringstream errors, sequence;
    const bool truth = summary.value("has_truth", false);
    int passed = 0;
    for (size_t i = 0; i < n; ++i) {
      const Row& r = rows[i];
      const double e = truth ? r.error_px : r.protocol_dt_px;
      if (r.localized && !std::isnan(e) && e >= 0 && (truth ? r.truly_correct : r.pass)) errors << e << "\n";
      passed += r.pass;
      sequence << i << " " << (r.pass ? "1" : "NaN") << " " << (r.pass ? "NaN" : "1") << " "
               << static_cast<double>(passed) / (i + 1) << "\n";
    }
    WriteFileAtomic((out / "errors.dat").string(), errors.str() + "\n");
    WriteFileAtomic((out / "sequence.dat").string(), sequence.str());
    const std::string what = truth ? "position error against the truth" : "protocol's position difference";
    RunGnuplot(o.gnuplot, (out / "errors.gp").string(),
               std::string(kPlotHead) + "set output '" + (out / "errors.png").string() + "'\n" +
                   "set title 'Distribution of the " + what + " (successes)'\n"
                   "set xlabel 'error, px (x " + FormatFixed(mm_per_px, 3) + " = mm)'\nset ylabel 'queries'\n"
                   "binwidth = 0.1\nbin(x) = binwidth * floor(x / binwidth) + binwidth / 2\n"
                   "set boxwidth binwidth * 0.9\nset style fill solid 0.7\nset xrange [0:*]\nset yrange [0:*]\n"
                   "plot '" + (out / "errors.dat").string() + "' using (bin($1)):(1.0) smooth frequency with boxes lc rgb '#3a7bd5' notitle\n");
    figures.push_back({"errors.png", "Distribution of the " + what + " of the successful queries."});
    RunGnuplot(o.gnuplot, (out / "sequence.gp").string(),
               std::string(kPlotHead) + "set output '" + (out / "sequence.png").string() + "'\n" +
                   "set title 'Success along the sequence'\nset xlabel 'query'\nset ylabel 'success'\n"
                   "set yrange [0:1.25]\nset key top center horizontal\n"
                   "plot '" + (out / "sequence.dat").string() + "' using 1:2 with impulses lw 2 lc rgb '#5cb85c' title 'passed', "
                   "'' using 1:3 with impulses lw 2 lc rgb '#d9534f' title 'failed', "
                   "'' using 1:4 with lines lw 2 lc rgb '#333333' title 'running success rate'\n");
    figures.push_back({"sequence.png", "Success of each query in sequence order, and the running success rate."});
    const json& t = summary["mean_times_ms"];
    std::ostringstream timing;
    for (const char* step : {"features", "projection", "search", "voting", "ransac"})
      timing << step << " " << t.value(step, 0.0) << "\n";
    WriteFileAtomic((out / "timing.dat").string(), timing.str());
    RunGnuplot(o.gnuplot, (out / "timing.gp").string(),
               std::string(kPlotHead) + "set output '" + (out / "timing.png").string() + "'\n" +
                   "set title 'Mean time per query and step (total " + FormatFixed(t.value("total", 0.0), 1) + " ms)'\n"
                   "set ylabel 'ms'\nset style fill solid 0.7\nset boxwidth 0.6\nset yrange [0:*]\n"
                   "plot '" + (out / "timing.dat").string() + "' using 0:2:xtic(1) with boxes lc rgb '#f0ad4e' notitle\n");
    figures.push_back({"timing.png", "Mean time per query of each localization step."});
  }
  if (!o.heatmap.empty()) {
    fs::copy_file(o.heatmap, out / "heatmap.png", fs::copy_options::overwrite_existing);
    figures.push_back({"heatmap.png", "Voting heat map of one query (paper Fig. 6): where the matches put the "
                                      "query's origin; the circle marks the winning peak."});
  }

  // Tables.
  const size_t localized = summary.value("localized", size_t(0));
  const size_t pass = summary.value("protocol_pass", size_t(0));
  std::vector<std::vector<std::string>> table = {{"measure", "value"},
                                                 {"queries", std::to_string(n)},
                                                 {"localized", std::to_string(localized)},
                                                 {"protocol success", std::to_string(pass) + " (" + Percent(n ? double(pass) / n : 0) + ")"},
                                                 {"temporal jumps", std::to_string(summary.value("jumps", 0))},
                                                 {"mean time per query", FormatFixed(summary["mean_times_ms"].value("total", 0.0), 1) + " ms"}};
  std::vector<std::vector<std::string>> confusion;
  if (summary.value("has_truth", false)) {
    const json& tr = summary["truth"];
    const json& c = summary["confusion"];
    table.push_back({"truly correct (30 px, 1.5 deg)", std::to_string(tr.value("correct", 0)) + " (" + Percent(tr.value("success_rate", 0.0)) + ")"});
    table.push_back({"wrong poses claimed as localized", std::to_string(tr.value("wrong_localized", 0))});
    table.push_back({"median error of successes", FormatFixed(tr.value("median_error_px", 0.0), 2) + " px = " +
                                                      FormatFixed(tr.value("median_error_mm", 0.0), 3) + " mm, " +
                                                      FormatFixed(tr.value("median_error_deg", 0.0), 3) + " deg"});
    confusion = {{"protocol \\ truth", "correct", "wrong"},
                 {"pass", std::to_string(c.value("pass_correct", 0)), std::to_string(c.value("pass_wrong", 0))},
                 {"fail", std::to_string(c.value("fail_correct", 0)), std::to_string(c.value("fail_wrong", 0))}};
  }

  std::string md = "# " + title + "\n\n" + MarkdownTable(table) + "\n";
  std::string html = "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>" + HtmlEscape(title) + "</title>\n" +
                     kHtmlStyle + "</head><body>\n<h1>" + HtmlEscape(title) + "</h1>\n" + HtmlTable(table);
  if (!confusion.empty()) {
    const std::string note = "How often the paper's protocol (no ground truth) agrees with the truth, over localized queries:";
    md += note + "\n\n" + MarkdownTable(confusion) + "\n";
    html += "<p>" + note + "</p>\n" + HtmlTable(confusion);
  }
  if (summary.contains("conditions")) {
    std::vector<std::vector<std::string>> by_condition = {{"condition", "frames", "correct", "success"}};
    for (const json& c : summary["conditions"]) {
      const size_t frames = c.value("frames", size_t(0));
      by_condition.push_back({c.value("title", std::string("?")), std::to_string(frames),
                              std::to_string(c.value("correct", size_t(0))),
                              frames ? Percent(c.value("success_rate", 0.0)) : std::string("-")});
    }
    const std::string note = std::string("Success per hard-day condition of the test frames (") + kConditionNote + "):";
    md += note + "\n\n" + MarkdownTable(by_condition) + "\n";
    html += "<p>" + HtmlEscape(note) + "</p>\n" + HtmlTable(by_condition);
  }
  json figures_json = json::array();
  for (const Figure& f : figures) {
    md += "![" + f.caption + "](" + f.file + ")\n\n" + f.caption + "\n\n";
    html += "<figure><img alt='" + f.file + "' src='data:image/png;base64," + Base64(ReadFileBytes((out / f.file).string())) +
            "'><figcaption>" + f.file + ": " + HtmlEscape(f.caption) + "</figcaption></figure>\n";
    figures_json.push_back({{"file", f.file}, {"caption", f.caption}});
  }
  html += "</body></html>\n";
  json report = summary;
  report["title"] = title;
  report["figures"] = figures_json;
  WriteFileAtomic((out / "report.md").string(), md);
  WriteFileAtomic((out / "report.html").string(), html);
  WriteFileAtomic((out / "report.json").string(), report.dump(2) + "\n");
  return (out / "report.html").string();
}

bool SimulationReportOptions::Check() const {
  if (sim_dir.empty()) return OptionError("report: --simulation needs the folder of mgps simulate-path --out");
  if (out_dir.empty()) return OptionError("report: --out is required");
  return true;
}

std::string WriteSimulationReport(const SimulationReportOptions& o) {
  if (!o.Check()) throw UsageError("report: invalid options (see message above)");
  const fs::path sim(o.sim_dir), out(o.out_dir);
  const std::string summary_path = (sim / "summary.json").string(), figure = (sim / "paths.png").string();
  for (const char* name : {"report.md", "report.html", "report.json", "paths.png"})
    RefuseOutputIsInput((out / name).string(), {summary_path, figure}, "report");
  const json summary = ReadJson(summary_path);
  const std::string png = ReadFileBytes(figure);
  if (png.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) != 0) throw FileError(figure, "not a PNG image");
  double fix_rms = 0, fix_max = 0;
  size_t frames = 0, tracked = 0, global = 0, lost = 0;
  json fused, alone;
  std::string path_name, texture;
  double length_m = 0;
  bool hard_day = false;
  try {
    path_name = summary.at("path").get<std::string>();
    length_m = summary.at("path_length_mm").get<double>() / 1000.0;
    texture = summary.at("ground").at("texture").get<std::string>();
    hard_day = summary.at("ground").value("hard_day", false);
    frames = summary.at("frames").get<size_t>();
    tracked = summary.at("modes").at("tracked").get<size_t>();
    global = summary.at("modes").at("global").get<size_t>();
    lost = summary.at("modes").at("lost").get<size_t>();
    fix_rms = summary.at("fix_error_rms_mm").get<double>();
    fix_max = summary.at("fix_error_max_mm").get<double>();
    fused = summary.at("cross_track").at("fused");
    alone = summary.at("cross_track").at("odometry_only");
  } catch (const json::exception& e) {
    throw FileError(summary_path, std::string("not a simulate-path summary: ") + e.what());
  }
  const std::string title = !o.title.empty() ? o.title
                                             : "mgps simulate-path: " + path_name + ", " + FormatFixed(length_m, 2) +
                                                   " m on " + texture + (hard_day ? " (hard day)" : "");
  auto run_row = [&](const char* name, const json& r) -> std::vector<std::string> {
    try {
      return {name, FormatFixed(r.at("rms_mm").get<double>(), 3), FormatFixed(r.at("max_mm").get<double>(), 2),
              FormatFixed(r.at("final_mm").get<double>(), 2), FormatFixed(r.at("duration_s").get<double>(), 2)};
    } catch (const json::exception& e) {
      throw FileError(summary_path, std::string("not a simulate-path summary: ") + e.what());
    }
  };
  const std::vector<std::vector<std::string>> runs = {
      {"run", "cross-track RMS mm", "max mm", "final mm", "duration s"},
      run_row("on fixes + odometry", fused),
      run_row("on odometry alone", alone)};
  const std::vector<std::vector<std::string>> fixes = {
      {"camera frames", "tracked", "global", "lost", "fix error RMS mm", "max mm"},
      {std::to_string(frames), std::to_string(tracked), std::to_string(global), std::to_string(lost),
       FormatFixed(fix_rms, 3), FormatFixed(fix_max, 3)}};
  const std::string caption =
      "The path (white) and the true trajectories on fixes + odometry (green) and on odometry alone (red) over "
      "the ground, global fixes and lost frames circled; below, the cross-track error of both over time (log "
      "scale).";
  fs::create_directories(out);
  WriteFileAtomic((out / "paths.png").string(), png);
  std::string md = "# " + title + "\n\n" + MarkdownTable(runs) + "\n" + MarkdownTable(fixes) + "\n![" + caption +
                   "](paths.png)\n\n" + caption + "\n";
  std::string html = "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>" + HtmlEscape(title) + "</title>\n" +
                     kHtmlStyle + "</head><body>\n<h1>" + HtmlEscape(title) + "</h1>\n" + HtmlTable(runs) +
                     HtmlTable(fixes) + "<figure><img alt='paths.png' src='data:image/png;base64," + Base64(png) +
                     "'><figcaption>paths.png: " + HtmlEscape(caption) + "</figcaption></figure>\n</body></html>\n";
  json report = summary;
  report["title"] = title;
  report["figures"] = json::array({{{"file", "paths.png"}, {"caption", caption}}});
  WriteFileAtomic((out / "report.md").string(), md);
  WriteFileAtomic((out / "report.html").string(), html);
  WriteFileAtomic((out / "report.json").string(), report.dump(2) + "\n");
  return (out / "report.html").string();
}

namespace {

// Rows = labels, columns = variants, cells = protocol success (truth success in brackets).
std::string WriteSummaryMatrix(const SummaryOptions& o) {
  std::vector<std::string> labels, variants;
  std::map<std::pair<std::string, std::string>, std::string> cells;
  for (const std::string& path : o.evals) {
    const json j = ReadJson(path);
    const std::string label = j.value("label", std::string("?"));
    const std::string variant = j.value("variant", std::string(""));
    if (std::find(labels.begin(), labels.end(), label) == labels.end()) labels.push_back(label);
    if (std::find(variants.begin(), variants.end(), variant) == variants.end()) variants.push_back(variant);
    std::string cell = Percent(j.value("success_rate", 0.0));
    if (j.value("has_truth", false)) cell += " (" + Percent(j["truth"].value("success_rate", 0.0)) + ")";
    cells[{label, variant}] = cell;
  }
  std::vector<std::vector<std::string>> rows(1);
  rows[0].push_back("texture");
  for (const std::string& v : variants) rows[0].push_back(v);
  for (const std::string& l : labels) {
    std::vector<std::string> row = {l};
    for (const std::string& v : variants) {
      auto it = cells.find({l, v});
      row.push_back(it == cells.end() ? "-" : it->second);
    }
    rows.push_back(row);
  }
  const std::string note = "Cells: success by the paper's protocol (in brackets: against the synthetic truth).";
  fs::create_directories(o.out_dir);
  const fs::path out(o.out_dir);
  std::string md = "# " + o.title + "\n\n" + MarkdownTable(rows) + "\n" + note + "\n";
  std::string html = "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>" + HtmlEscape(o.title) + "</title>\n" +
                     kHtmlStyle + "</head><body>\n<h1>" + HtmlEscape(o.title) + "</h1>\n" + HtmlTable(rows) + "<p>" +
                     HtmlEscape(note) + "</p></body></html>\n";
  AppendConditionTable(o, &md, &html);
  WriteFileAtomic((out / "summary.md").string(), md);
  WriteFileAtomic((out / "summary.html").string(), html);
  json j = json::array();
  for (size_t r = 1; r < rows.size(); ++r) {
    json row;
    for (size_t c = 0; c < rows[0].size(); ++c) row[rows[0][c]] = rows[r][c];
    j.push_back(row);
  }
  WriteFileAtomic((out / "summary.json").string(), j.dump(2) + "\n");
  return (out / "summary.md").string();
}

}  // namespace

std::string WriteSummary(const SummaryOptions& o) {
  if (!o.Check()) throw UsageError("report --summary: invalid options (see message above)");
  for (const char* name : {"summary.md", "summary.html", "summary.json", "summary_conditions.json"})
    RefuseOutputIsInput((fs::path(o.out_dir) / name).string(), o.evals, "report --summary");
  if (o.matrix) return WriteSummaryMatrix(o);
  struct Cell {
    size_t queries = 0;
    double rate = -1, truth_rate = -1, median_mm = -1, time_ms = -1;
    size_t wrong = 0;
  };
  std::map<std::string, std::map<int, Cell>> by_label;
  std::vector<std::string> order;
  for (const std::string& path : o.evals) {
    const json j = ReadJson(path);
    const std::string label = j.value("label", std::string("?"));
    if (!by_label.count(label)) order.push_back(label);
    Cell& c = by_label[label][j.value("dims", 0)];
    c.queries = j.value("queries", size_t(0));
    c.rate = j.value("success_rate", 0.0);
    c.time_ms = j["mean_times_ms"].value("total", 0.0);
    if (j.value("has_truth", false)) {
      c.truth_rate = j["truth"].value("success_rate", 0.0);
      c.median_mm = j["truth"].value("median_error_mm", 0.0);
      c.wrong = j["truth"].value("wrong_localized", size_t(0));
    }
  }
  std::vector<std::vector<std::string>> rows = {{"Texture", "# frames", "Rate-8", "Rate-16", "Truth-8", "Truth-16",
                                                 "Wrong localized (8/16)", "Median error (mm, 16)", "Time per query (ms, 16)"}};
  auto rate = [](const std::map<int, Cell>& m, int d, bool truth) {
    auto it = m.find(d);
    if (it == m.end()) return std::string("-");
    const double r = truth ? it->second.truth_rate : it->second.rate;
    return r < 0 ? std::string("-") : Percent(r);
  };
  for (const std::string& label : order) {
    const auto& m = by_label[label];
    const Cell& any = m.begin()->second;
    auto c16 = m.count(16) ? m.at(16) : any;
    const std::string wrong = (m.count(8) ? std::to_string(m.at(8).wrong) : "-") + " / " +
                              (m.count(16) ? std::to_string(m.at(16).wrong) : "-");
    rows.push_back({label, std::to_string(any.queries), rate(m, 8, false), rate(m, 16, false), rate(m, 8, true),
                    rate(m, 16, true), wrong, c16.median_mm < 0 ? "-" : FormatFixed(c16.median_mm, 3),
                    c16.time_ms < 0 ? "-" : FormatFixed(c16.time_ms, 1)});
  }
  fs::create_directories(o.out_dir);
  const std::string note =
      "Rate: the paper's protocol (match with the map image, 30 px / 1.5 deg). Truth: against the "
      "synthetic ground truth (same thresholds). Wrong localized: poses claimed as localized that "
      "are wrong by the truth.";
  std::string md = "# " + o.title + "\n\n" + MarkdownTable(rows) + "\n" + note + "\n";
  std::string html = "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>" + HtmlEscape(o.title) +
                     "</title>\n" + kHtmlStyle + "</head><body>\n<h1>" + HtmlEscape(o.title) + "</h1>\n" +
                     HtmlTable(rows) + "<p>" + HtmlEscape(note) + "</p></body></html>\n";
  AppendConditionTable(o, &md, &html);
  json j = json::array();
  for (size_t r = 1; r < rows.size(); ++r) {
    json row;
    for (size_t c = 0; c < rows[0].size(); ++c) row[rows[0][c]] = rows[r][c];
    j.push_back(row);
  }
  const fs::path out(o.out_dir);
  WriteFileAtomic((out / "summary.md").string(), md);
  WriteFileAtomic((out / "summary.html").string(), html);
  WriteFileAtomic((out / "summary.json").string(), j.dump(2) + "\n");
  return (out / "summary.md").string();
}

}  // namespace mgps
