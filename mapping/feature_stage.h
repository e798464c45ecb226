// The `mgps features` stage: SIFT for every frame of a capture into WORK/features/<frame>.feat.
//
// Keypoints are stored undistorted (ideal pixels of the capture's camera), so every later stage
// works in coordinates that a rigid map_from_frame moves into the map. A frame is skipped when
// its .feat is newer than its image, was made with the same settings (WORK/features/
// settings.txt records them; a change recomputes everything) and is whole: its header's sizes
// match the file's size and its settings tag is that of these settings (InspectFeatureFile), so
// a truncated file, or one left by an interrupted run with other settings, is made again.
// The stage holds WORK/features locked (FolderLock, exclusive) while it runs: a second
// `mgps features` into the same work folder fails at once with a FileError naming it.
#pragma once

#include <string>

#include "core/features.h"
#include "core/progress.h"
#include "datasets/capture.h"

namespace mgps {

struct FeatureStageOptions {
  SiftOptions sift;
  // Threads over frames (0 = all).
  int threads = 0;
  // Recompute every frame even if its .feat is up to date.
  bool force = false;

  bool Check() const;
};

struct FeatureStageSummary {
  size_t extracted = 0;
  size_t skipped = 0;
  // Frames whose .feat was newer than the image but truncated, foreign or of other settings
  // (made again; counted in extracted).
  size_t repaired = 0;
  size_t keypoints = 0;  // total over the extracted frames
  double seconds = 0.0;
};

// Runs the stage. Throws FileError for unreadable images or a frame of the wrong size.
FeatureStageSummary RunFeatureStage(const Capture& capture, const std::string& work_dir,
                                    const FeatureStageOptions& options,
                                    const ProgressCallback& progress = nullptr);

}  // namespace mgps
