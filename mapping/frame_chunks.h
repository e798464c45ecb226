// Chunks of a capture's frames: the tasks of a stage run as a job array (scripts/slurm/,
// docs/scale.md). `mgps features --chunks K --chunk k` and `mgps match --chunks K --chunk k`
// each do chunk k of K; the chunks of any K together do exactly what the whole-capture run does,
// and their outputs are byte-identical to it.
#pragma once

#include <cstddef>
#include <string>

namespace mgps {

// Frames [begin, end) in capture order.
struct FrameChunk {
  size_t begin = 0;
  size_t end = 0;

  size_t size() const { return end - begin; }
  bool Contains(size_t position) const { return position >= begin && position < end; }
};

// Which part of a capture a stage works on: the whole capture (chunks = 0) or one chunk of it.
struct ChunkSelection {
  // Chunks the capture is cut into (0 = no chunks: the whole capture).
  int chunks = 0;
  // The chunk this run does, 0 .. chunks - 1 (-1 = none).
  int chunk = -1;

  bool whole() const { return chunks == 0; }
  // Logs and returns false when chunk is out of range, or given without chunks. `stage` names
  // the stage in the message ("features").
  bool Check(const std::string& stage) const;
  // Check, and for a stage that can merge its chunk files (`merge`): a merge takes chunks and no
  // chunk, and chunks without a merge take a chunk. `one` says what one chunk's run does, for
  // the message ("match one chunk").
  bool CheckWithMerge(const std::string& stage, bool merge, const std::string& one) const;
};

// Chunk k of K over n frames: [floor(k n / K), floor((k + 1) n / K)). Every frame lies in exactly
// one chunk; chunks differ in size by at most one frame (some are empty when K > n).
FrameChunk ChunkOfFrames(size_t frames, int chunks, int chunk);

// "chunk k of K" (for file names and messages: "3-of-8").
std::string ChunkName(int chunks, int chunk);

}  // namespace mgps
