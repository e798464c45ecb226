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

std::vector<int> StrongestSpread(const std::vector<float>& x, const std::vector<float>& y,
                                 const std::vector<float>& strength, int k, int cells) {
  const int n = static_cast<int>(x.size());
  std::vector<int> out;
  if (k <= 0 || k >= n) {
    for (int i = 0; i < n; ++i) out.push_back(i);
    return out;
  }
  float x0 = x[0], x1 = x[0], y0 = y[0], y1 = y[0];
  for (int i = 1; i < n; ++i) {
    x0 = std::min(x0, x[i]), x1 = std::max(x1, x[i]);
    y0 = std::min(y0, y[i]), y1 = std::max(y1, y[i]);
  }
  auto cell_of = [&](float v, float lo, float hi) {
    const int c = hi > lo ? static_cast<int>((v - lo) / (hi - lo) * cells) : 0;
    return std::clamp(c, 0, cells - 1);
  };
  std::vector<std::vector<int>> by_cell(static_cast<size_t>(cells) * cells);
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return strength[a] > strength[b]; });
  for (int i : order) by_cell[cell_of(y[i], y0, y1) * cells + cell_of(x[i], x0, x1)].push_back(i);
  std::vector<size_t> next(by_cell.size(), 0);
  while (static_cast<int>(out.size()) < k) {
    // This round's candidates, strongest first.
    std::vector<int> round;
    for (size_t c = 0; c < by_cell.size(); ++c)
      if (next[c] < by_cell[c].size()) round.push_back(by_cell[c][next[c]++]);
    std::stable_sort(round.begin(), round.end(), [&](int a, int b) {
      return strength[a] != strength[b] ? strength[a] > strength[b] : a < b;
    });
    for (int i : round) {
      if (static_cast<int>(out.size()) >= k) break;
      out.push_back(i);
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace mgps
