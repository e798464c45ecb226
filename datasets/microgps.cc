#include "datasets/microgps.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include <Eigen/LU>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "datasets/pose_table.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

std::string TrimLine(std::string s) {
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ' || s.back() == '\t')) s.pop_back();
  size_t a = 0;
  while (a < s.size() && (s[a] == ' ' || s[a] == '\t')) ++a;
  return s.substr(a);
}

// Places src at dst: a hard link where possible, otherwise a copy.
void PlaceFile(const std::string& src, const std::string& dst, bool link) {
  std::error_code ec;
  fs::create_directories(fs::path(dst).parent_path(), ec);
  fs::remove(dst, ec);
  if (link) {
    fs::create_hard_link(src, dst, ec);
    if (!ec) return;
  }
  fs::copy_file(src, dst, fs::copy_options::overwrite_existing, ec);
  if (ec) throw FileError(src, "cannot copy to " + dst + ": " + ec.message());
}

}  // namespace

std::string MicroGpsDatabasePath(const std::string& root) { return (fs::path(root) / "database.txt").string(); }

std::vector<MicroGpsImage> ReadMicroGpsDatabase(const std::string& path) {
  std::istringstream in(ReadFileBytes(path));  // bounded: a device or FIFO cannot read forever
  // The layout has no header: non-blank lines alternate image path and matrix.
  std::vector<std::pair<std::string, int>> lines;  // text, line number
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    line = TrimLine(line);
    if (!line.empty()) lines.emplace_back(line, line_no);
  }
  if (lines.empty()) throw FileError(path, "empty database list");
  if (lines.size() % 2 != 0)
    throw FileError(path + ":" + std::to_string(lines.back().second),
                    "odd number of lines: expected pairs of image path and 9 floats");
  std::vector<MicroGpsImage> images;
  for (size_t i = 0; i < lines.size(); i += 2) {
    const std::string where = path + ":" + std::to_string(lines[i + 1].second);
    std::istringstream s(lines[i + 1].first);
    Eigen::Matrix3d m;
    for (int k = 0; k < 9; ++k) {
      std::string cell;
      if (!(s >> cell)) throw FileError(where, "expected 9 numbers (row-major 3x3), got " + std::to_string(k));
      char* end = nullptr;
      m(k / 3, k % 3) = std::strtod(cell.c_str(), &end);
      if (end == cell.c_str() || *end)
        throw FileError(where, "bad number '" + cell + "' (expected 9 numbers, row-major 3x3)");
      if (!std::isfinite(m(k / 3, k % 3))) throw FileError(where, "non-finite matrix value '" + cell + "'");
    }
    std::string extra;
    if (s >> extra) throw FileError(where, "more than 9 numbers on the matrix line");
    if (std::abs(m(2, 0)) > 1e-6 || std::abs(m(2, 1)) > 1e-6 || std::abs(m(2, 2) - 1) > 1e-6)
      throw FileError(where, "last matrix row must be 0 0 1");
    const double det = m.topLeftCorner<2, 2>().determinant();
    if (std::abs(det - 1.0) > 0.05) throw FileError(where, "matrix is not a rigid transform");
    if (std::abs(m(0, 2)) > kMaxCoordinatePx || std::abs(m(1, 2)) > kMaxCoordinatePx)
      throw FileError(where, "translation beyond the " + std::to_string(static_cast<long long>(kMaxCoordinatePx)) +
                                 " px any map holds");
    images.push_back({lines[i].first, Rigid2::FromMatrix(m)});
  }
  return images;
}

void WriteMicroGpsDatabase(const std::string& path, const std::vector<MicroGpsImage>& images) {
  std::ostringstream s;
  s << std::setprecision(12);
  for (const MicroGpsImage& im : images) {
    const Eigen::Matrix3d m = im.map_from_frame.ToMatrix();
    s << im.path << "\n";
    for (int k = 0; k < 9; ++k) s << m(k / 3, k % 3) << (k == 8 ? "\n" : " ");
  }
  WriteFileAtomic(path, s.str());
}

std::vector<std::string> ReadTestList(const std::string& path) {
  std::istringstream in(ReadFileBytes(path));
  std::vector<std::string> images;
  std::string line;
  while (std::getline(in, line)) {
    line = TrimLine(line);
    if (!line.empty() && line[0] != '#') images.push_back(line);
  }
  if (images.empty()) throw FileError(path, "test list has no images");
  return images;
}

void WriteTestList(const std::string& path, const std::vector<std::string>& images) {
  std::string s;
  for (const std::string& im : images) s += im + "\n";
  WriteFileAtomic(path, s);
}

FeatureSet ReadMicroGpsFeatures(const std::string& path) {
  const std::string bytes = ReadFileBytes(path);
  ByteReader r(path, bytes.data(), bytes.size());
  if (bytes.size() < 8) throw FileError(path, "truncated: no N, D header");
  const int32_t n = r.Get<int32_t>();
  const int32_t d = r.Get<int32_t>();
  if (n < 0 || d <= 0 || d > 4096)
    throw FileError(path, "bad header N=" + std::to_string(n) + " D=" + std::to_string(d) +
                              " (not a Micro-GPS feature file?)");
  const uint64_t expected = uint64_t(n) * (5 + uint64_t(d)) * sizeof(float);
  if (r.remaining() != expected)
    throw FileError(path, "size does not match N=" + std::to_string(n) + " D=" + std::to_string(d) +
                              ": expected " + std::to_string(expected + 8) + " bytes, file has " +
                              std::to_string(bytes.size()));
  FeatureSet f;
  f.keypoints.resize(n);
  f.descriptors.create(n, d, CV_32F);
  for (int32_t i = 0; i < n; ++i) {
    Keypoint& k = f.keypoints[i];
    k.x = r.Get<float>();
    k.y = r.Get<float>();
    k.angle = r.Get<float>();
    k.scale = r.Get<float>();
    k.response = r.Get<float>();
    r.GetBytes(f.descriptors.ptr<float>(i), d * sizeof(float));
    const std::string problem = KeypointProblem(k);
    if (!problem.empty()) throw FileError(path, "feature " + std::to_string(i) + ": " + problem);
    const float* row = f.descriptors.ptr<float>(i);
    if (!std::all_of(row, row + d, [](float v) { return std::isfinite(v); }))
      throw FileError(path, "feature " + std::to_string(i) + ": non-finite descriptor value");
  }
  return f;
}

void WriteMicroGpsFeatures(const std::string& path, const FeatureSet& features) {
  ByteWriter w;
  w.Put<int32_t>(static_cast<int32_t>(features.size()));
  w.Put<int32_t>(features.dim());
  for (size_t i = 0; i < features.size(); ++i) {
    const Keypoint& k = features.keypoints[i];
    for (float v : {k.x, k.y, k.angle, k.scale, k.response}) w.Put(v);
    w.PutBytes(features.descriptors.ptr<float>(static_cast<int>(i)),
               features.dim() * sizeof(float));
  }
  WriteFileAtomic(path, w.bytes());
}

bool ImportMicroGpsOptions::Check() const {
  if (root.empty()) return std::cerr << "import-microgps: --microgps is required\n", false;
  if (out.empty()) return std::cerr << "import-microgps: --out is required\n", false;
  if (!(mm_per_px > 0)) return std::cerr << "import-microgps: --mm-per-px must be positive\n", false;
  return true;
}

Capture ImportMicroGps(const ImportMicroGpsOptions& options) {
  if (!options.Check()) throw UsageError("import-microgps: invalid options");
  RefuseOutputIsInput(options.out, {options.root, (fs::path(options.root) / "database.txt").string()},
                      "import-microgps");
  Capture capture;
  capture.dir = options.out;
  std::vector<MicroGpsImage> images;
  std::string list_dir = options.root;
  if (options.test_list.empty()) {
    images = ReadMicroGpsDatabase(MicroGpsDatabasePath(options.root));
    capture.info.session = "database";
    capture.info.truth_source = "microgps-database";
  } else {
    const fs::path list = fs::path(options.test_list).is_absolute()
                              ? fs::path(options.test_list)
                              : fs::path(options.root) / options.test_list;
    list_dir = list.parent_path().string();
    for (const std::string& p : ReadTestList(list.string())) images.push_back({p, Rigid2()});
    capture.info.session = "test";
  }
  const cv::Mat first = ReadGrayImage((fs::path(list_dir) / images.front().path).string());
  const double height_mm = 260.0;
  capture.info.camera = CameraModel::Nominal(first.cols, first.rows, options.mm_per_px, height_mm);
  capture.info.name = fs::path(options.root).filename().string();
  capture.info.texture = options.texture;
  for (size_t i = 0; i < images.size(); ++i) {
    const std::string src = (fs::path(list_dir) / images[i].path).string();
    if (!fs::exists(src)) throw FileError(src, "image listed in the dataset is missing");
    FrameRecord f;
    f.index = static_cast<FrameId>(i);
    f.file = "images/" + fs::path(images[i].path).filename().string();
    PlaceFile(src, (fs::path(options.out) / f.file).string(), options.link_images);
    f.has_truth = options.test_list.empty();
    f.truth_map_from_frame = images[i].map_from_frame;
    capture.frames.push_back(f);
  }
  WriteCapture(capture);
  return capture;
}

bool ExportMicroGpsOptions::Check() const {
  if (capture.empty()) return std::cerr << "export-microgps: --capture is required\n", false;
  if (out.empty()) return std::cerr << "export-microgps: --out is required\n", false;
  return true;
}

void ExportMicroGps(const ExportMicroGpsOptions& options) {
  if (!options.Check()) throw UsageError("export-microgps: invalid options");
  std::vector<std::string> inputs = CaptureIndexFiles(options.capture);
  for (const std::string& f : CaptureIndexFiles(options.test_capture)) inputs.push_back(f);
  inputs.push_back(options.poses_csv);
  RefuseOutputIsInput(options.out, inputs, "export-microgps");
  const Capture capture = ReadCapture(options.capture);
  std::map<FrameId, Rigid2> poses;
  if (!options.poses_csv.empty()) {
    for (const FramePose& p : ReadPoseTable(options.poses_csv)) poses[p.index] = p.map_from_frame;
  } else {
    if (!capture.HasTruth())
      throw FileError(options.capture, "capture has no poses: pass --poses POSES_CSV");
    for (const FrameRecord& f : capture.frames) poses[f.index] = f.truth_map_from_frame;
  }
  std::vector<MicroGpsImage> images;
  for (const FrameRecord& f : capture.frames) {
    auto it = poses.find(f.index);
    if (it == poses.end()) continue;  // frames the map did not place
    const std::string rel = "database/" + fs::path(f.file).filename().string();
    PlaceFile(capture.ImagePath(f), (fs::path(options.out) / rel).string(), true);
    images.push_back({rel, it->second});
  }
  if (images.empty()) throw FileError(options.capture, "no frame has a pose to export");
  WriteMicroGpsDatabase(MicroGpsDatabasePath(options.out), images);
  LogInfo("wrote " + std::to_string(images.size()) + " database images to " + options.out);
  if (!options.test_capture.empty()) {
    const Capture test = ReadCapture(options.test_capture);
    const std::string seq = "sequence_" + (test.info.name.empty() ? std::string("test") : test.info.name);
    std::vector<std::string> list;
    for (const FrameRecord& f : test.frames) {
      const std::string rel = seq + "/" + fs::path(f.file).filename().string();
      PlaceFile(test.ImagePath(f), (fs::path(options.out) / rel).string(), true);
      list.push_back(rel);
    }
    WriteTestList((fs::path(options.out) / (seq + ".test")).string(), list);
    LogInfo("wrote " + std::to_string(list.size()) + " test images and " + seq + ".test");
  }
}

}  // namespace mgps
