#include "mapping/frame_chunks.h"

#include <cassert>

#include "core/options.h"

namespace mgps {

bool ChunkSelection::Check(const std::string& stage) const {
  if (chunks < 0) return OptionError(stage + ": chunks must be >= 0");
  if (chunks == 0 && chunk != -1) return OptionError(stage + ": --chunk needs --chunks");
  if (chunks > 0 && (chunk < -1 || chunk >= chunks))
    return OptionError(stage + ": chunk must be in 0.." + std::to_string(chunks - 1));
  return true;
}

bool ChunkSelection::CheckWithMerge(const std::string& stage, bool merge, const std::string& one) const {
  if (!Check(stage)) return false;
  if (merge && (whole() || chunk >= 0))
    return OptionError(stage + ": --merge takes --chunks K (the chunks to merge) and no --chunk");
  if (!merge && !whole() && chunk < 0)
    return OptionError(stage + ": --chunks needs --chunk k (" + one + ") or --merge (merge them)");
  return true;
}

FrameChunk ChunkOfFrames(size_t frames, int chunks, int chunk) {
  assert(chunks > 0 && chunk >= 0 && chunk < chunks);
  const auto k = static_cast<unsigned long long>(chunk);
  const auto n = static_cast<unsigned long long>(frames);
  FrameChunk c;
  c.begin = static_cast<size_t>(k * n / static_cast<unsigned long long>(chunks));
  c.end = static_cast<size_t>((k + 1) * n / static_cast<unsigned long long>(chunks));
  return c;
}

std::string ChunkName(int chunks, int chunk) {
  return std::to_string(chunk) + "-of-" + std::to_string(chunks);
}

}  // namespace mgps
