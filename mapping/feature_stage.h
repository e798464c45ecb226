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
//
// Chunks (options.frames, frame_chunks.h): a run over chunk k of K does only that chunk's frames
// and holds WORK/features shared and WORK/features/.mgps.lock.<k>-of-<K> exclusive, so the
// chunks of a job array run side by side while a whole-capture run is kept out. Each .feat is
// written atomically and a frame's features do not depend on the chunking, so the files are
// those of the whole run. A chunk run leaves settings.txt alone: the whole-capture run after the
// chunks (it finds every frame up to date by its tag and inspects only the headers) writes it,
// so settings.txt still means "every frame done". Without settings.txt a frame counts as up to
// date by its file's settings tag; with a settings.txt of other settings a whole run makes every
// frame again.
#pragma once

#include <string>

#include "core/features.h"
#include "core/progress.h"
#include "datasets/capture.h"
#include "mapping/frame_chunks.h"

namespace mgps {

struct FeatureStageOptions {
  // The capture folder and its work folder (WORK/features is written).
  std::string capture;
  std::string work;
  SiftOptions sift;
  // Threads over frames (0 = all).
  int threads = 0;
  // Recompute every frame even if its .feat is up to date.
  bool force = false;
  // The frames to do: the whole capture, or one chunk of it (a task of a job array).
  ChunkSelection frames;

  bool Check() const;
};

struct FeatureStageSummary {
  // Frames of this run (the capture's, or the chunk's).
  size_t frames = 0;
  size_t extracted = 0;
  size_t skipped = 0;
  // Frames whose .feat was newer than the image but truncated, foreign or of other settings
  // (made again; counted in extracted).
  size_t repaired = 0;
  size_t keypoints = 0;  // total over the extracted frames
  double seconds = 0.0;
};

// Runs the stage (progress: loop "frames"). Throws UsageError for bad options, FileError for an
// unreadable capture or image or a frame of the wrong size, and for a work folder that another
// features run holds.
FeatureStageSummary RunFeatureStage(const FeatureStageOptions& options, const StageProgress& progress = {});

}  // namespace mgps
