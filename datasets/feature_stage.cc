#include "datasets/feature_stage.h"

#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <sstream>

#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "core/parallel.h"

namespace mgps {
namespace fs = std::filesystem;

bool FeatureStageOptions::Check() const {
  if (threads < 0) {
    std::cerr << "features: threads must be >= 0\n";
    return false;
  }
  return sift.Check();
}

std::string FeaturePath(const std::string& work_dir, const FrameRecord& frame) {
  return (fs::path(work_dir) / "features" / (fs::path(frame.file).stem().string() + ".feat")).string();
}

FeatureSet ExtractFrameFeatures(const std::string& image_path, const CameraModel& camera,
                                const SiftOptions& sift) {
  const cv::Mat image = ReadGrayImage(image_path);
  const std::string small = SiftImageProblem(image.cols, image.rows, sift);
  if (!small.empty()) throw FileError(image_path, small);
  if (image.cols != camera.width || image.rows != camera.height) {
    throw FileError(image_path, "image is " + std::to_string(image.cols) + "x" +
                                    std::to_string(image.rows) + ", the camera is " +
                                    std::to_string(camera.width) + "x" +
                                    std::to_string(camera.height));
  }
  FeatureSet features = ExtractSift(image, sift);
  if (camera.HasDistortion()) {
    for (Keypoint& k : features.keypoints) {
      const Eigen::Vector2d p = camera.Undistort(Eigen::Vector2d(k.x, k.y));
      k.x = static_cast<float>(p.x());
      k.y = static_cast<float>(p.y());
    }
  }
  return features;
}

std::string FeatureSettingsPath(const std::string& work_dir) {
  return (fs::path(work_dir) / "features" / "settings.txt").string();
}

std::string FeatureSettingsText(const SiftOptions& s, const CameraModel& c) {
  std::ostringstream t;
  t.precision(12);
  t << "mgps features v3\ndownscale " << s.downscale << "\nmax_features " << s.max_features;
  // Only when set, so that the settings of features made before the option still match.
  if (s.keypoint_grid != 0) t << "\nkeypoint_grid " << s.keypoint_grid;
  t
    << "\noctave_layers " << s.octave_layers << "\ncontrast_threshold " << s.contrast_threshold
    << "\nmin_features_per_mpx " << s.min_features_per_mpx << "\nadaptive_fill " << s.adaptive_fill
    << "\nmin_contrast_threshold " << s.min_contrast_threshold
    << "\nedge_threshold " << s.edge_threshold << "\nsigma " << s.sigma << "\ncamera " << c.width
    << " " << c.height << " " << c.fx << " " << c.fy << " " << c.cx << " " << c.cy << " " << c.k1
    << " " << c.k2 << " " << c.p1 << " " << c.p2 << " " << c.k3 << "\n";
  return t.str();
}


FeatureStageSummary RunFeatureStage(const Capture& capture, const std::string& work_dir,
                                    const FeatureStageOptions& options,
                                    const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("features: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  const std::string settings_path = FeatureSettingsPath(work_dir);
  const std::string settings = FeatureSettingsText(options.sift, capture.info.camera);
  const uint32_t tag = FeatureSettingsTag(settings);
  // One writer at a time: a second `mgps features` into this folder fails here, at once.
  const FolderLock lock((fs::path(work_dir) / "features").string(), FolderLock::Mode::kExclusive, "features");
  bool same_settings = false;
  if (fs::exists(settings_path)) same_settings = ReadFileBytes(settings_path) == settings;

  FeatureStageSummary summary;
  std::atomic<size_t> done{0}, skipped{0}, keypoints{0}, repaired{0};
  // Frames are the parallel unit; OpenCV's own threads would only compete with them.
  const int cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);
  try {
    ParallelFor(capture.frames.size(), options.threads, [&](size_t i) {
      const FrameRecord& frame = capture.frames[i];
      const std::string image = capture.ImagePath(frame);
      const std::string out = FeaturePath(work_dir, frame);
      // Up to date: newer than its image, whole (header sizes against the file's size) and made
      // with these settings (its tag), so a truncated file or one of a run with other settings
      // is made again.
      std::error_code ec;
      bool fresh = !options.force && same_settings && fs::exists(out) &&
                   fs::last_write_time(out, ec) >= fs::last_write_time(image, ec);
      if (fresh) {
        const FeatureFileInfo info = InspectFeatureFile(out);
        fresh = info.problem.empty() && info.settings_tag == tag;
        if (!fresh) ++repaired;
      }
      if (fresh) {
        ++skipped;
      } else {
        const FeatureSet f = ExtractFrameFeatures(image, capture.info.camera, options.sift);
        keypoints += f.size();
        WriteFeatures(out, f, tag);
      }
      const size_t d = ++done;
      if (progress) progress(d, capture.frames.size());
    });
  } catch (...) {
    cv::setNumThreads(cv_threads);
    throw;
  }
  cv::setNumThreads(cv_threads);
  summary.skipped = skipped;
  summary.repaired = repaired;
  // Touched only when something changed, so a rerun that did nothing leaves later stages (and
  // Make targets depending on settings.txt) up to date.
  if (!same_settings || skipped < capture.frames.size()) WriteFileAtomic(settings_path, settings);
  summary.extracted = capture.frames.size() - summary.skipped;
  summary.keypoints = keypoints;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace mgps
