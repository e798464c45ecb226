#include "database/results_file.h"

#include <GeographicLib/LocalCartesian.hpp>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>
#include <utility>

#include "core/csv.h"
#include "core/error.h"
#include "core/log.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

// The t_*_ms columns and the LocateTimings field each holds.
const std::pair<const char*, double LocateTimings::*> kTimingColumns[] = {
    {"t_features_ms", &LocateTimings::features}, {"t_projection_ms", &LocateTimings::projection},
    {"t_search_ms", &LocateTimings::search},     {"t_voting_ms", &LocateTimings::voting},
    {"t_ransac_ms", &LocateTimings::ransac},     {"t_total_ms", &LocateTimings::total}};

// The count columns and the LocateResult field each holds.
const std::pair<const char*, int LocateResult::*> kCountColumns[] = {
    {"features", &LocateResult::features},     {"matches", &LocateResult::matches},
    {"peak_votes", &LocateResult::peak_votes}, {"second_peak_votes", &LocateResult::second_peak_votes},
    {"inliers", &LocateResult::inliers},       {"second_inliers", &LocateResult::second_inliers}};

// The pose on the globe: ",lat,lon,heading_deg" (empty cells without an anchor).
std::string GeoCells(const Rigid2& m, const ResultsLayout& layout, const GeographicLib::LocalCartesian* geo) {
  if (!geo) return ",,,";
  // Map x axis at azimuth az (clockwise from north), map y 90 degrees clockwise from it.
  const double az = layout.geo_anchor->azimuth_deg * M_PI / 180.0;
  const double x = m.t.x() * layout.mm_per_px * 1e-3, y = m.t.y() * layout.mm_per_px * 1e-3;
  const double east = x * std::sin(az) + y * std::cos(az);
  const double north = x * std::cos(az) - y * std::sin(az);
  double lat, lon, h;
  geo->Reverse(east, north, 0.0, lat, lon, h);
  double heading = std::fmod(layout.geo_anchor->azimuth_deg + m.theta * 180.0 / M_PI, 360.0);
  if (heading < 0) heading += 360.0;
  return "," + FormatFixed(lat, 9) + "," + FormatFixed(lon, 9) + "," + FormatFixed(heading, 4);
}

}  // namespace

std::string ResultsCsvText(const std::vector<ResultRow>& rows, const ResultsLayout& layout) {
  std::unique_ptr<GeographicLib::LocalCartesian> geo;
  if (layout.geo_anchor)
    geo = std::make_unique<GeographicLib::LocalCartesian>(
        layout.geo_anchor->latitude_deg, layout.geo_anchor->longitude_deg, layout.geo_anchor->height_m);
  std::ostringstream csv;
  csv << "image,localized,x_px,y_px,theta,scale,x_mm,y_mm,lat,lon,heading_deg";
  for (const auto& [name, field] : kCountColumns) csv << "," << name;
  csv << ",rms_px,confidence,log10_nfa,reason,deblur_deg";
  for (const auto& [name, field] : kTimingColumns) csv << "," << name;
  if (layout.truth) csv << ",err_px,err_deg,correct";
  if (layout.mode) csv << ",mode";
  csv << "\n";
  for (const ResultRow& row : rows) {
    const LocateResult& r = row.locate;
    csv << CsvQuote(row.image) << "," << (r.localized ? 1 : 0);
    if (r.localized) {
      const Rigid2& m = r.map_from_frame;
      csv << "," << FormatFixed(m.t.x(), 3) << "," << FormatFixed(m.t.y(), 3) << "," << FormatFixed(m.theta, 6) << ","
          << FormatFixed(r.scale, 5) << "," << FormatFixed(m.t.x() * layout.mm_per_px, 3) << ","
          << FormatFixed(m.t.y() * layout.mm_per_px, 3) << GeoCells(m, layout, geo.get());
    } else {
      csv << ",,,,,,,,,";
    }
    for (const auto& [name, field] : kCountColumns) csv << "," << r.*field;
    csv << "," << FormatFixed(r.rms_px, 3) << "," << FormatFixed(r.confidence, 4) << "," << FormatFixed(r.log10_nfa, 1)
        << "," << CsvQuote(r.reason) << "," << (r.localized && r.deblur_deg >= 0 ? FormatFixed(r.deblur_deg, 1) : "");
    for (const auto& [name, field] : kTimingColumns) csv << "," << FormatFixed(r.timings.*field * 1e3, 2);
    if (layout.truth) {
      if (row.error)
        csv << "," << FormatFixed(row.error->px, 3) << "," << FormatFixed(row.error->deg, 4) << ","
            << (row.correct ? 1 : 0);
      else
        csv << ",,,0";
    }
    if (layout.mode) csv << "," << row.mode;
    csv << "\n";
  }
  return csv.str();
}

std::vector<ResultRow> ReadResultsCsv(const std::string& path) {
  if (!fs::exists(path)) throw FileError(path, "no such results file");
  const CsvTable table = CsvTable::Read(path);
  table.Require({"image", "localized", "x_px", "y_px", "theta"}, "not a locate results file");
  std::vector<ResultRow> out;
  for (const CsvRow& cells : table.rows()) {
    ResultRow row;
    LocateResult& r = row.locate;
    row.image = cells.Text("image");
    if (row.image.empty()) cells.Fail("empty image name");
    r.localized = cells.Integer("localized", 0, 1) == 1;
    if (r.localized) {
      r.map_from_frame = Rigid2(cells.Number("theta"), cells.Coordinate("x_px"), cells.Coordinate("y_px"));
      r.scale = cells.Number("scale", 1.0);
    }
    for (const auto& [name, field] : kCountColumns)
      r.*field = static_cast<int>(cells.Integer(name, 0, std::numeric_limits<int>::max(), 0));
    r.rms_px = cells.Number("rms_px", 0.0);
    r.confidence = cells.Number("confidence", 0.0);
    r.log10_nfa = cells.Number("log10_nfa", 0.0);
    r.reason = cells.Text("reason");
    r.deblur_deg = cells.Empty("deblur_deg") ? -1.0 : cells.Number("deblur_deg");
    for (const auto& [name, field] : kTimingColumns) {
      const double ms = cells.Number(name, 0.0);
      if (ms < 0) cells.Fail(std::string("negative time in column ") + name);
      r.timings.*field = ms * 1e-3;
    }
    if (r.localized && !cells.Empty("err_px")) {
      row.error = PoseError{cells.Number("err_px"), cells.Number("err_deg")};
      row.correct = cells.Integer("correct", 0, 1) == 1;
    }
    row.mode = cells.Text("mode");
    out.push_back(std::move(row));
  }
  if (out.empty()) throw FileError(path, "results file has no queries");
  return out;
}

}  // namespace mgps
