// Seeded random subsets, portable across standard libraries (no std::shuffle or distributions,
// whose algorithms are implementation-defined), so a database is the same on every machine.
#pragma once

#include <cstdint>
#include <vector>

namespace mgps {

// SplitMix64 of x: a well-mixed 64-bit hash, used to derive per-item seeds.
uint64_t MixSeed(uint64_t x);
// The seed of item `index` of a sampling run seeded by `seed`.
uint64_t ItemSeed(uint64_t seed, uint64_t index);

// k distinct indices of [0, n) drawn uniformly at random, sorted ascending; all of them when
// k <= 0 or k >= n.
std::vector<int> SampleIndices(int n, int k, uint64_t seed);

// k indices of points (x, y, strength) spread over their bounding box and strongest first: the
// box is cut into cells x cells; round after round every cell gives its strongest remaining
// point (cells in order of that point's strength) until k are taken. Sorted ascending; all of
// them when k <= 0 or k >= n. Deterministic (ties by index).
std::vector<int> StrongestSpread(const std::vector<float>& x, const std::vector<float>& y,
                                 const std::vector<float>& strength, int k, int cells = 4);

}  // namespace mgps
