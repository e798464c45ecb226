#include "database/sampling.h"

#include <algorithm>
#include <numeric>

namespace mgps {

uint64_t MixSeed(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

uint64_t ItemSeed(uint64_t seed, uint64_t index) { return MixSeed(MixSeed(seed) ^ index); }

std::vector<int> SampleIndices(int n, int k, uint64_t seed) {
  std::vector<int> all(std::max(n, 0));
  std::iota(all.begin(), all.end(), 0);
  if (k <= 0 || k >= n) return all;
  // Partial Fisher-Yates over a SplitMix64 stream.
  uint64_t state = MixSeed(seed);
  for (int i = 0; i < k; ++i) {
    state = MixSeed(state);
    const int j = i + static_cast<int>(state % static_cast<uint64_t>(n - i));
    std::swap(all[i], all[j]);
  }
  all.resize(k);
  std::sort(all.begin(), all.end());
  return all;
}

}  // namespace mgps
