#include "mapping/feature_stage.h"

#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "core/options.h"
#include "core/parallel.h"
#include "datasets/work_dir.h"

namespace mgps {
namespace fs = std::filesystem;

bool FeatureStageOptions::Check() const {
  if (threads < 0) return OptionError("features: threads must be >= 0");
  return sift.Check();
}


FeatureStageSummary RunFeatureStage(const Capture& capture, const std::string& work_dir,
                                    const FeatureStageOptions& options,
                                    const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("features: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  const std::string settings_path = WorkDir(work_dir).FeatureSettings();
  const std::string settings = FeatureSettingsText(options.sift, capture.info.camera);
  const uint32_t tag = FeatureSettingsTag(settings);
  // One writer at a time: a second `mgps features` into this folder fails here, at once.
  const FolderLock lock((fs::path(work_dir) / "features").string(), FolderLock::Mode::kExclusive, "features");
  bool same_settings = false;
  if (fs::exists(settings_path)) same_settings = ReadFileBytes(settings_path) == settings;

  FeatureStageSummary summary;
  std::atomic<size_t> skipped{0}, keypoints{0}, repaired{0};
  // Frames are the parallel unit; OpenCV's own threads would only compete with them.
  {
    const SingleThreadedOpenCv cv_threads;
    ParallelForWithProgress(capture.frames.size(), options.threads, progress, [&](size_t i) {
      const FrameRecord& frame = capture.frames[i];
      const std::string image = capture.ImagePath(frame);
      const std::string out = WorkDir(work_dir).Features(frame);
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
    });
  }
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
