#include "datasets/capture.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr int kCaptureVersion = 1;
const char* kFramesHeader = "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded";
// Bounds of frames.csv values beyond which a file is refused as corrupt: timestamps within
// +-285 years of the epoch (exact in a double), frame scales at most 100 x nominal.
constexpr int64_t kMaxTimestampUs = int64_t(1) << 53;
constexpr double kMaxScale = 100.0;
constexpr int kMaxFrameSidePx = 100000;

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
  // Beyond Check: magnitudes no camera has (a frame side of 10^5 px is 16 m at 0.16 mm/px).
  auto bad = [](double v, double lo, double hi) { return !(std::isfinite(v) && v >= lo && v <= hi); };
  if (c.width > kMaxFrameSidePx || c.height > kMaxFrameSidePx)
    throw FileError(path, "camera " + std::to_string(c.width) + "x" + std::to_string(c.height) +
                              " px: a side beyond " + std::to_string(kMaxFrameSidePx) + " px");
  if (bad(c.fx, 1e-3, 1e7) || bad(c.fy, 1e-3, 1e7)) throw FileError(path, "camera fx, fy must be finite in [0.001, 1e7] px");
  if (bad(c.cx, -kMaxCoordinatePx, kMaxCoordinatePx) || bad(c.cy, -kMaxCoordinatePx, kMaxCoordinatePx))
    throw FileError(path, "camera cx, cy must be finite within 1e7 px");
  if (bad(c.mm_per_px, 1e-9, 1e6)) throw FileError(path, "camera mm_per_px must be finite in (0, 1e6]");
  if (bad(c.height_mm, 1e-9, 1e9)) throw FileError(path, "camera height_mm must be finite in (0, 1e9]");
  return c;
}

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

std::unordered_map<FrameId, const FrameRecord*> Capture::FramesById() const {
  std::unordered_map<FrameId, const FrameRecord*> by_id;
  for (const FrameRecord& f : frames) by_id[f.index] = &f;
  return by_id;
}

std::string GeoAnchorProblem(const GeoAnchor& a) {
  auto within = [](double v, double bound) { return std::isfinite(v) && std::abs(v) <= bound; };
  if (within(a.latitude_deg, 90) && within(a.longitude_deg, 360) && within(a.height_m, 1e7) &&
      within(a.azimuth_deg, 360))
    return "";
  return "out of range (latitude within 90, longitude within 360 degrees, height within 1e7 m, azimuth within "
         "360 degrees, all finite)";
}

Capture ReadCapture(const std::string& dir, bool require_images) {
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
      const std::string problem = GeoAnchorProblem(a);
      if (!problem.empty()) throw FileError(json_path, "geo_anchor " + problem);
      capture.info.geo_anchor = a;
    }
  } catch (const json::exception& e) {
    throw FileError(json_path, std::string("bad field: ") + e.what());
  }

  const std::string csv_path = (fs::path(dir) / "frames.csv").string();
  if (!fs::exists(csv_path)) throw FileError(csv_path, "no such file");
  // Without a header line the columns are the writer's, in order (files of early versions).
  const CsvTable table = CsvTable::Read(csv_path, "index", kFramesHeader);
  table.Require({"index", "file", "timestamp_us"}, "frames.csv header must name index, file and timestamp_us");
  if (table.Has("gt_x") || table.Has("gt_y") || table.Has("gt_theta"))
    table.Require({"gt_x", "gt_y", "gt_theta"}, "frames.csv ground truth needs gt_x, gt_y and gt_theta together");
  std::map<FrameId, int> seen;  // index -> line
  for (const CsvRow& row : table.rows()) {
    FrameRecord f;
    f.index = static_cast<FrameId>(row.Integer("index", 0, std::numeric_limits<FrameId>::max()));
    f.file = row.Text("file");
    if (f.file.empty()) row.Fail("empty file name");
    f.timestamp_us = row.Integer("timestamp_us", -kMaxTimestampUs, kMaxTimestampUs);
    if (!row.Empty("gt_x")) {
      f.has_truth = true;
      f.truth_map_from_frame = Rigid2(row.Number("gt_theta"), row.Coordinate("gt_x"), row.Coordinate("gt_y"));
      f.truth_scale = row.Number("gt_scale", 1.0);
      if (!(f.truth_scale > 0 && f.truth_scale <= kMaxScale))
        row.Fail("gt_scale " + row.Text("gt_scale") + " is outside (0, " + std::to_string(int(kMaxScale)) + "]");
    } else if (!row.Empty("gt_y") || !row.Empty("gt_theta") || !row.Empty("gt_scale")) {
      row.Fail("gt_y, gt_theta or gt_scale given without gt_x");
    }
    if (!row.Empty("occluded")) {
      f.occluded = row.Number("occluded");
      if (!(f.occluded >= 0 && f.occluded <= 1)) row.Fail("occluded " + row.Text("occluded") + " is outside [0, 1]");
    }
    for (const ConditionColumn& k : ConditionColumns())
      f.conditions.*k.field = row.Number(k.name, FrameConditions::kUnknown);
    const auto [it, fresh] = seen.emplace(f.index, row.line());
    if (!fresh)
      row.Fail("duplicate frame index " + std::to_string(f.index) + " (first at line " + std::to_string(it->second) + ")");
    capture.frames.push_back(f);
  }
  if (capture.frames.empty()) throw FileError(csv_path, "capture has no frames");
  for (const FrameRecord& f : capture.frames) {
    const std::string image = capture.ImagePath(f);
    if (require_images && !fs::exists(image))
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
