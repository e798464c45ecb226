#include "eval/protocol.h"

#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>

#include "core/error.h"
#include "core/image_io.h"
#include "core/pose_error.h"
#include "core/options.h"
#include "datasets/microgps.h"
#include "datasets/pose_table.h"
#include "datasets/work_dir.h"

namespace mgps {
namespace fs = std::filesystem;

MapView::MapView(std::vector<Image> images, int width, int height,
                 std::function<FeatureSet(size_t)> load)
    : images_(std::move(images)), width_(width), height_(height), load_(std::move(load)) {
  cache_.resize(images_.size());
}

std::unique_ptr<MapView> MapView::FromCapture(const Capture& capture, const std::string& work_dir,
                                              const MapPosesSource& poses) {
  std::vector<Image> images;
  std::vector<std::string> feature_paths;
  for (const MapFramePose& p : ReadMapPoses(capture, poses)) {
    images.push_back({p.frame->index, p.frame->file, p.map_from_frame.ToRigid(), p.map_from_frame.scale});
    feature_paths.push_back(WorkDir(work_dir).Features(*p.frame));
  }
  for (const std::string& p : feature_paths)
    if (!fs::exists(p)) throw FileError(p, "map features missing (run mgps features first)");
  return std::make_unique<MapView>(
      std::move(images), capture.info.camera.width, capture.info.camera.height,
      [feature_paths](size_t k) { return ReadFeatures(feature_paths[k]); });
}

std::unique_ptr<MapView> MapView::FromMicroGps(const std::string& root, const SiftOptions& sift) {
  const std::vector<MicroGpsImage> db = ReadMicroGpsDatabase(MicroGpsDatabasePath(root));
  std::vector<Image> images;
  std::vector<std::string> paths;
  for (size_t i = 0; i < db.size(); ++i) {
    images.push_back({static_cast<FrameId>(i), db[i].path, db[i].map_from_frame});
    paths.push_back((fs::path(root) / db[i].path).string());
  }
  // Micro-GPS frames carry no calibration: an undistorted camera of the first image's size.
  const cv::Mat first = ReadGrayImage(paths.front());
  const CameraModel camera = CameraModel::Nominal(first.cols, first.rows, 0.16, 260.0);
  return std::make_unique<MapView>(
      std::move(images), camera.width, camera.height,
      [paths, camera, sift](size_t k) { return ExtractFrameFeatures(paths[k], camera, sift); });
}

int MapView::MostOverlapping(const Rigid2& map_from_query, double* fraction) const {
  // Sample the query footprint on a grid and count the samples inside each nearby image.
  constexpr int kGrid = 8;
  std::vector<Eigen::Vector2d> samples;
  for (int j = 0; j < kGrid; ++j)
    for (int i = 0; i < kGrid; ++i)
      samples.push_back(map_from_query * Eigen::Vector2d((i + 0.5) * width_ / kGrid, (j + 0.5) * height_ / kGrid));
  const Eigen::Vector2d centre = FrameCentre(width_, height_);
  const Eigen::Vector2d query_centre = map_from_query * centre;
  const double reach2 = std::pow(std::hypot(width_, height_), 2);
  int best = -1, best_count = 0;
  for (size_t k = 0; k < images_.size(); ++k) {
    if ((images_[k].map_from_frame * centre - query_centre).squaredNorm() > reach2) continue;
    const Rigid2 frame_from_map = images_[k].map_from_frame.Inverse();
    int count = 0;
    for (const Eigen::Vector2d& s : samples) {
      const Eigen::Vector2d p = frame_from_map * s;
      count += p.x() >= -0.5 && p.y() >= -0.5 && p.x() < width_ - 0.5 && p.y() < height_ - 0.5;
    }
    if (count > best_count) {
      best_count = count;
      best = static_cast<int>(k);
    }
  }
  if (fraction) *fraction = static_cast<double>(best_count) / samples.size();
  return best;
}

std::shared_ptr<const FeatureSet> MapView::Features(size_t k) const {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (cache_[k]) return cache_[k];
  }
  auto f = std::make_shared<const FeatureSet>(load_(k));
  std::lock_guard<std::mutex> lock(mutex_);
  if (!cache_[k]) cache_[k] = f;
  return cache_[k];
}

bool ProtocolOptions::Check() const {
  if (!thresholds.Check()) return OptionError("eval: thresholds must be positive");
  if (min_correspondences < 3) return OptionError("eval: min-correspondences must be >= 3");
  if (!(min_overlap >= 0 && min_overlap <= 1)) return OptionError("eval: min-overlap must be in [0, 1]");
  return match.Check() && ransac.Check();
}

ProtocolVerdict VerifyPrediction(const FeatureSet& query, const Rigid2& predicted,
                                 const MapView& map, const ProtocolOptions& options) {
  ProtocolVerdict v;
  v.map_image = map.MostOverlapping(predicted, &v.overlap);
  if (v.map_image < 0 || v.overlap < options.min_overlap) {
    v.reason = "no overlapping map image";
    return v;
  }
  const std::shared_ptr<const FeatureSet> image = map.Features(v.map_image);
  RansacOptions ransac = options.ransac;
  ransac.min_inliers = std::min(ransac.min_inliers, options.min_correspondences);
  const Eigen::Vector2d centre = FrameCentre(map.width(), map.height());
  const PairFit fit = FitFramePair(query, *image, options.match, ransac, options.similarity, centre);
  v.correspondences = fit.ransac.success ? static_cast<int>(fit.ransac.inliers.size()) : 0;
  if (v.correspondences < options.min_correspondences) {
    v.reason = "too few correspondences";
    return v;
  }
  const MapView::Image& m = map.image(v.map_image);
  v.fitted = RigidAtPoint(Sim2(m.scale, m.map_from_frame.theta, m.map_from_frame.t) * fit.similarity, centre);
  const PoseError difference = ComputePoseError(v.fitted, Sim2(predicted), centre);
  v.translation_px = difference.px;
  v.rotation_deg = difference.deg;
  v.pass = options.thresholds.IsCorrect(difference);
  if (!v.pass) v.reason = difference.px <= options.thresholds.max_px ? "rotation" : "translation";
  return v;
}

}  // namespace mgps
