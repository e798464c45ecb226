#include "mapping/feature_stage.h"

#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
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
  if (capture.empty() || work.empty()) return OptionError("features: the capture and work folders are required");
  if (threads < 0) return OptionError("features: threads must be >= 0");
  if (!frames.Check("features")) return false;
  if (!frames.whole() && frames.chunk < 0) return OptionError("features: --chunks needs --chunk");
  return sift.Check();
}


FeatureStageSummary RunFeatureStage(const FeatureStageOptions& options, const StageProgress& progress) {
  if (!options.Check()) throw UsageError("features: invalid options (see message above)");
  const Capture capture = ReadCapture(options.capture);
  const std::string& work_dir = options.work;
  const auto start = std::chrono::steady_clock::now();
  const std::string settings_path = WorkDir(work_dir).FeatureSettings();
  const std::string settings = FeatureSettingsText(options.sift, capture.info.camera);
  const uint32_t tag = FeatureSettingsTag(settings);
  const std::string features_dir = WorkDir(work_dir).FeaturesDir();
  const bool whole = options.frames.whole();
  // One whole-capture writer at a time, or any number of chunk writers, one per chunk: a second
  // `mgps features` into this folder (or chunk) fails here, at once.
  const FolderLock lock(features_dir, whole ? FolderLock::Mode::kExclusive : FolderLock::Mode::kShared,
                        "features");
  std::unique_ptr<FolderLock> chunk_lock;
  FrameChunk chunk{0, capture.frames.size()};
  if (!whole) {
    const std::string name = ChunkName(options.frames.chunks, options.frames.chunk);
    chunk_lock = std::make_unique<FolderLock>(features_dir, FolderLock::Mode::kExclusive,
                                              "features (chunk " + name + ")",
                                              std::string(FolderLock::kDefaultName) + "." + name);
    chunk = ChunkOfFrames(capture.frames.size(), options.frames.chunks, options.frames.chunk);
  }
  // Settings as settings.txt records them: the same, other (a whole run then makes every frame
  // again) or none yet (the first run, or chunks ran: each file's tag decides).
  const bool have_settings = fs::exists(settings_path);
  const bool same_settings = have_settings && ReadFileBytes(settings_path) == settings;
  const bool trust_tags = same_settings || !have_settings || !whole;

  FeatureStageSummary summary;
  summary.frames = chunk.size();
  std::atomic<size_t> skipped{0}, keypoints{0}, repaired{0};
  // Frames are the parallel unit; OpenCV's own threads would only compete with them.
  {
    const SingleThreadedOpenCv cv_threads;
    ParallelForWithProgress(chunk.size(), options.threads, progress.Loop("frames"), [&](size_t k) {
      const FrameRecord& frame = capture.frames[chunk.begin + k];
      const std::string image = capture.ImagePath(frame);
      const std::string out = WorkDir(work_dir).Features(frame);
      // Up to date: newer than its image, whole (header sizes against the file's size) and made
      // with these settings (its tag), so a truncated file or one of a run with other settings
      // is made again.
      std::error_code ec;
      bool fresh = !options.force && trust_tags && fs::exists(out) &&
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
  // Make targets depending on settings.txt) up to date; never by a chunk (see the header).
  if (whole && (!same_settings || skipped < capture.frames.size())) WriteFileAtomic(settings_path, settings);
  summary.extracted = chunk.size() - summary.skipped;
  summary.keypoints = keypoints;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace mgps
