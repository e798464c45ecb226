#include "datasets/capture.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr int kCaptureVersion = 1;
const char* kFramesHeader = "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded";

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  std::istringstream s(line);
  while (std::getline(s, cell, ',')) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

double ParseDouble(const std::string& text, const std::string& where, const char* column) {
  try {
    size_t used = 0;
    const double v = std::stod(text, &used);
    if (used != text.size()) throw std::invalid_argument("trailing");
    return v;
  } catch (const std::exception&) {
    throw FileError(where, std::string("bad number '") + text + "' in column " + column);
  }
}

CameraModel CameraFromJson(const json& j, const std::string& path) {
  CameraModel c;
  try {
    c.width = j.at("width").get<int>();
    c.height = j.at("height").get<int>();
    c.fx = j.at("fx").get<double>();
    c.fy = j.at("fy").get<double>();
    c.cx = j.at("cx").get<double>();
    c.cy = j.at("cy").get<double>();
    c.mm_per_px = j.at("mm_per_px").get<double>();
    c.height_mm = j.value("height_mm", c.height_mm);
    if (j.contains("distortion")) {
      const auto d = j.at("distortion").get<std::vector<double>>();
      if (d.size() != 5) throw FileError(path, "camera.distortion must have 5 values k1 k2 p1 p2 k3");
      c.k1 = d[0];
      c.k2 = d[1];
      c.p1 = d[2];
      c.p2 = d[3];
      c.k3 = d[4];
    }
  } catch (const json::exception& e) {
    throw FileError(path, std::string("bad camera: ") + e.what());
  }
  if (!c.Check()) throw FileError(path, "camera values out of range (see message above)");
  return c;
}

// Column positions of a frames.csv, bound by header name (-1 = absent).
struct FramesColumns {
  int index = -1, file = -1, timestamp = -1, gt_x = -1, gt_y = -1, gt_theta = -1, gt_scale = -1,
      occluded = -1;
  std::vector<int> conditions;  // parallel to ConditionColumns()

  static FramesColumns FromHeader(const std::vector<std::string>& names, const std::string& where) {
    std::map<std::string, int> at;
    for (size_t i = 0; i < names.size(); ++i) at.emplace(names[i], static_cast<int>(i));
    auto find = [&](const std::string& name) {
      auto it = at.find(name);
      return it == at.end() ? -1 : it->second;
    };
    FramesColumns c;
    c.index = find("index");
    c.file = find("file");
    c.timestamp = find("timestamp_us");
    if (c.index < 0 || c.file < 0 || c.timestamp < 0)
      throw FileError(where, "header must name index, file and timestamp_us");
    c.gt_x = find("gt_x");
    c.gt_y = find("gt_y");
    c.gt_theta = find("gt_theta");
    c.gt_scale = find("gt_scale");
    c.occluded = find("occluded");
    for (const ConditionColumn& k : ConditionColumns()) c.conditions.push_back(find(k.name));
    return c;
  }
};

}  // namespace

bool FrameConditions::Any() const {
  for (const ConditionColumn& c : ConditionColumns())
    if (!std::isnan(this->*c.field)) return true;
  return false;
}

const std::vector<ConditionColumn>& ConditionColumns() {
  static const std::vector<ConditionColumn> columns = {
      {"tilt_deg", &FrameConditions::tilt_deg},
      {"tilt_dir_deg", &FrameConditions::tilt_dir_deg},
      {"light", &FrameConditions::light},
      {"light_x", &FrameConditions::light_x},
      {"light_y", &FrameConditions::light_y},
      {"sun", &FrameConditions::sun},
      {"sun_dir_deg", &FrameConditions::sun_dir_deg},
      {"shadow", &FrameConditions::shadow},
      {"gain", &FrameConditions::gain},
      {"gamma", &FrameConditions::gamma},
      {"noise_sigma", &FrameConditions::noise_sigma},
      {"motion_blur_px", &FrameConditions::motion_blur_px},
      {"defocus_px", &FrameConditions::defocus_px},
      {"jpeg_quality", &FrameConditions::jpeg_quality},
      {"occluder_fraction", &FrameConditions::occluder_fraction},
  };
  return columns;
}

std::string Capture::ImagePath(const FrameRecord& frame) const {
  return (fs::path(dir) / frame.file).string();
}

bool Capture::HasTruth() const {
  if (frames.empty()) return false;
  for (const FrameRecord& f : frames)
    if (!f.has_truth) return false;
  return true;
}

Capture ReadCapture(const std::string& dir) {
  Capture capture;
  capture.dir = dir;
  if (!fs::is_directory(dir)) throw FileError(dir, "capture folder does not exist");
  const std::string json_path = (fs::path(dir) / "capture.json").string();
  json j;
  try {
    j = json::parse(ReadFileBytes(json_path));
  } catch (const json::exception& e) {
    throw FileError(json_path, std::string("malformed JSON: ") + e.what());
  }
  try {
    if (j.value("format", std::string()) != "mgps-capture")
      throw FileError(json_path, "not an mgps capture (\"format\" must be \"mgps-capture\")");
    const int version = j.value("version", 0);
    if (version != kCaptureVersion)
      throw FileError(json_path, "capture version " + std::to_string(version) + " not supported");
    capture.info.name = j.value("name", fs::path(dir).filename().string());
    capture.info.texture = j.value("texture", std::string("unknown"));
    capture.info.session = j.value("session", std::string("database"));
    capture.info.truth_source = j.value("truth_source", std::string());
    capture.info.camera = CameraFromJson(j.at("camera"), json_path);
    if (j.contains("geo_anchor")) {
      const json& g = j.at("geo_anchor");
      GeoAnchor a;
      a.latitude_deg = g.at("latitude_deg").get<double>();
      a.longitude_deg = g.at("longitude_deg").get<double>();
      a.height_m = g.value("height_m", 0.0);
      a.azimuth_deg = g.value("azimuth_deg", 90.0);
      capture.info.geo_anchor = a;
    }
  } catch (const json::exception& e) {
    throw FileError(json_path, std::string("bad field: ") + e.what());
  }

  const std::string csv_path = (fs::path(dir) / "frames.csv").string();
  std::ifstream in(csv_path);
  if (!in) throw FileError(csv_path, "no such file");
  std::string line;
  int line_no = 0;
  std::set<FrameId> seen;
  // Without a header line the columns are the writer's, in order.
  FramesColumns col = FramesColumns::FromHeader(SplitCsv(kFramesHeader), csv_path);
  bool have_header = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    const std::string where = csv_path + ":" + std::to_string(line_no);
    const std::vector<std::string> c = SplitCsv(line);
    // The header: the first line, when it names the index column (columns in any order).
    if (!have_header && capture.frames.empty() && std::find(c.begin(), c.end(), "index") != c.end()) {
      col = FramesColumns::FromHeader(c, where);
      have_header = true;
      continue;
    }
    if (line.rfind("index,", 0) == 0) continue;  // a repeated header
    auto cell = [&](int k) -> const std::string& {
      static const std::string empty;
      return k >= 0 && k < static_cast<int>(c.size()) ? c[k] : empty;
    };
    if (static_cast<int>(c.size()) <= std::max({col.index, col.file, col.timestamp}))
      throw FileError(where, "expected at least index,file,timestamp_us");
    FrameRecord f;
    f.index = static_cast<FrameId>(ParseDouble(cell(col.index), where, "index"));
    f.file = cell(col.file);
    if (f.file.empty()) throw FileError(where, "empty file name");
    f.timestamp_us = static_cast<int64_t>(ParseDouble(cell(col.timestamp), where, "timestamp_us"));
    if (!cell(col.gt_x).empty()) {
      f.has_truth = true;
      f.truth_map_from_frame = Rigid2(ParseDouble(cell(col.gt_theta), where, "gt_theta"),
                                      ParseDouble(cell(col.gt_x), where, "gt_x"),
                                      ParseDouble(cell(col.gt_y), where, "gt_y"));
      if (!cell(col.gt_scale).empty()) f.truth_scale = ParseDouble(cell(col.gt_scale), where, "gt_scale");
    }
    if (!cell(col.occluded).empty()) f.occluded = ParseDouble(cell(col.occluded), where, "occluded");
    const std::vector<ConditionColumn>& names = ConditionColumns();
    for (size_t k = 0; k < names.size(); ++k) {
      const std::string& v = cell(col.conditions[k]);
      if (!v.empty()) f.conditions.*names[k].field = ParseDouble(v, where, names[k].name);
    }
    if (!seen.insert(f.index).second)
      throw FileError(where, "duplicate frame index " + std::to_string(f.index));
    capture.frames.push_back(f);
  }
  if (capture.frames.empty()) throw FileError(csv_path, "capture has no frames");
  for (const FrameRecord& f : capture.frames) {
    const std::string image = capture.ImagePath(f);
    if (!fs::exists(image))
      throw FileError(image, "frame " + std::to_string(f.index) + " listed in frames.csv is missing");
  }
  return capture;
}

std::vector<std::string> CaptureIndexFiles(const std::string& dir) {
  if (dir.empty()) return {};
  return {dir, (fs::path(dir) / "capture.json").string(), (fs::path(dir) / "frames.csv").string()};
}

bool HoldsCapture(const std::string& dir) {
  std::error_code ec;
  return !dir.empty() && fs::exists(fs::path(dir) / "frames.csv", ec);
}

void WriteCapture(const Capture& capture) {
  const CameraModel& c = capture.info.camera;
  json j;
  j["format"] = "mgps-capture";
  j["version"] = kCaptureVersion;
  j["name"] = capture.info.name;
  j["texture"] = capture.info.texture;
  j["session"] = capture.info.session;
  j["truth_source"] = capture.info.truth_source;
  j["camera"] = {{"width", c.width},         {"height", c.height},
                 {"fx", c.fx},               {"fy", c.fy},
                 {"cx", c.cx},               {"cy", c.cy},
                 {"distortion", {c.k1, c.k2, c.p1, c.p2, c.k3}},
                 {"mm_per_px", c.mm_per_px}, {"height_mm", c.height_mm}};
  if (capture.info.geo_anchor) {
    const GeoAnchor& a = *capture.info.geo_anchor;
    j["geo_anchor"] = {{"latitude_deg", a.latitude_deg},
                       {"longitude_deg", a.longitude_deg},
                       {"height_m", a.height_m},
                       {"azimuth_deg", a.azimuth_deg}};
  }
  WriteFileAtomic((fs::path(capture.dir) / "capture.json").string(), j.dump(2) + "\n");

  bool conditions = false;
  for (const FrameRecord& f : capture.frames) conditions |= f.conditions.Any();
  std::ostringstream csv;
  csv << kFramesHeader;
  if (conditions)
    for (const ConditionColumn& k : ConditionColumns()) csv << "," << k.name;
  csv << "\n" << std::setprecision(10);
  for (const FrameRecord& f : capture.frames) {
    csv << f.index << "," << f.file << "," << f.timestamp_us << ",";
    if (f.has_truth) {
      csv << f.truth_map_from_frame.t.x() << "," << f.truth_map_from_frame.t.y() << ","
          << f.truth_map_from_frame.theta << "," << f.truth_scale;
    } else {
      csv << ",,,";
    }
    csv << ",";
    if (f.occluded >= 0) csv << f.occluded;
    if (conditions) {
      for (const ConditionColumn& k : ConditionColumns()) {
        csv << ",";
        const double v = f.conditions.*k.field;
        if (!std::isnan(v)) csv << v;
      }
    }
    csv << "\n";
  }
  WriteFileAtomic((fs::path(capture.dir) / "frames.csv").string(), csv.str());
}

}  // namespace mgps
