// The descriptor kd-tree: its exact search is the brute-force k nearest, its bounded search
// scans no more leaves than asked and keeps a high recall on clustered data like PCA
// descriptors.
#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include <gtest/gtest.h>

#include "database/descriptor_index.h"

namespace mgps {
namespace {

// n rows of dims floats around `clusters` centres (descriptors of one ground cluster in PCA
// space), values like projected SIFT (about +-0.3).
std::vector<float> ClusteredRows(int n, int dims, int clusters, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> centre(0.0f, 0.2f), spread(0.0f, 0.06f);
  std::vector<float> c(static_cast<size_t>(clusters) * dims);
  for (float& v : c) v = centre(rng);
  std::vector<float> out(static_cast<size_t>(n) * dims);
  std::uniform_int_distribution<int> pick(0, clusters - 1);
  for (int i = 0; i < n; ++i) {
    const int k = pick(rng);
    for (int d = 0; d < dims; ++d) out[static_cast<size_t>(i) * dims + d] = c[static_cast<size_t>(k) * dims + d] + spread(rng);
  }
  return out;
}

std::vector<Neighbour> BruteForce(const std::vector<float>& data, int dims, const float* q, int k) {
  std::vector<Neighbour> all;
  const int n = static_cast<int>(data.size() / dims);
  for (int i = 0; i < n; ++i) {
    float s = 0;
    for (int d = 0; d < dims; ++d) s += (data[static_cast<size_t>(i) * dims + d] - q[d]) * (data[static_cast<size_t>(i) * dims + d] - q[d]);
    all.push_back({s, i});
  }
  std::sort(all.begin(), all.end(), [](const Neighbour& a, const Neighbour& b) {
    return a.distance2 != b.distance2 ? a.distance2 < b.distance2 : a.index < b.index;
  });
  all.resize(std::min<size_t>(all.size(), k));
  return all;
}

TEST(DescriptorIndex, ExactSearchIsTheBruteForceKNearest) {
  for (int dims : {8, 16}) {
    const std::vector<float> data = ClusteredRows(3000, dims, 40, dims);
    const std::vector<float> queries = ClusteredRows(200, dims, 40, 100 + dims);
    for (int leaf : {1, 10, 32}) {
      const DescriptorIndex index(data.data(), 3000, dims, leaf);
      std::vector<Neighbour> got;
      for (int j = 0; j < 200; ++j) {
        const float* q = &queries[static_cast<size_t>(j) * dims];
        index.Search(q, 8, 0, &got);
        const std::vector<Neighbour> want = BruteForce(data, dims, q, 8);
        ASSERT_EQ(got.size(), want.size());
        for (size_t r = 0; r < want.size(); ++r) {
          EXPECT_EQ(got[r].index, want[r].index) << "dims " << dims << " leaf " << leaf << " query " << j;
          EXPECT_FLOAT_EQ(got[r].distance2, want[r].distance2);
        }
      }
    }
  }
}

TEST(DescriptorIndex, FewerRowsThanNeighboursAndDuplicates) {
  const std::vector<float> data = {0, 0, 1, 1, 1, 1, 1, 1, 2, 2};  // 5 rows of 2 dims, 3 equal
  const DescriptorIndex index(data.data(), 5, 2, 1);
  std::vector<Neighbour> got;
  const float q[2] = {1, 1};
  index.Search(q, 8, 0, &got);
  ASSERT_EQ(got.size(), 5u);
  EXPECT_EQ(got[0].index, 1);  // ties by row
  EXPECT_EQ(got[1].index, 2);
  EXPECT_EQ(got[2].index, 3);
  EXPECT_FLOAT_EQ(got[0].distance2, 0.0f);
  const DescriptorIndex empty(data.data(), 0, 2, 4);
  empty.Search(q, 3, 0, &got);
  EXPECT_TRUE(got.empty());
}

TEST(DescriptorIndex, BoundedSearchScansAtMostItsLeavesAndKeepsRecall) {
  const int dims = 16, n = 20000;
  const std::vector<float> data = ClusteredRows(n, dims, 200, 5);
  // Queries: perturbed map rows, as a query descriptor is a noisy copy of a stored one.
  std::mt19937_64 rng(9);
  std::normal_distribution<float> noise(0.0f, 0.02f);
  std::uniform_int_distribution<int> pick(0, n - 1);
  const DescriptorIndex index(data.data(), n, dims, 16);
  int hits = 0, queries = 500;
  std::vector<Neighbour> got;
  for (int j = 0; j < queries; ++j) {
    std::vector<float> q(dims);
    const int row = pick(rng);
    for (int d = 0; d < dims; ++d) q[d] = data[static_cast<size_t>(row) * dims + d] + noise(rng);
    int scanned = 0;
    index.Search(q.data(), 8, 24, &got, &scanned);
    EXPECT_LE(scanned, 24);
    ASSERT_EQ(got.size(), 8u);
    const std::vector<Neighbour> want = BruteForce(data, dims, q.data(), 1);
    hits += got[0].index == want[0].index;
  }
  // Measured 0.99; a broken priority order drops it far below.
  EXPECT_GE(hits, 0.9 * queries);
}

// A bounded search over uint8 codes (UseCodes) finds what the same search over their decoded
// floats finds, with the same distances but for rounding; off-grid rows are refused.
TEST(DescriptorIndex, CodedLeavesFindWhatTheirFloatsFind) {
  const int dims = 16, n = 20000;
  std::vector<float> data = ClusteredRows(n, dims, 200, 5);
  std::vector<float> offset(dims), step(dims);
  for (int d = 0; d < dims; ++d) {
    float lo = 1e30f, hi = -1e30f;
    for (int i = 0; i < n; ++i) lo = std::min(lo, data[size_t(i) * dims + d]), hi = std::max(hi, data[size_t(i) * dims + d]);
    offset[d] = lo;
    step[d] = (hi - lo) / 255;
  }
  DescriptorIndex off_grid(data.data(), n, dims, 32);
  EXPECT_FALSE(off_grid.UseCodes(offset.data(), step.data()));
  EXPECT_FALSE(off_grid.has_codes());
  for (int i = 0; i < n; ++i)
    for (int d = 0; d < dims; ++d) {
      float& v = data[size_t(i) * dims + d];
      v = offset[d] + step[d] * std::round((v - offset[d]) / step[d]);
    }
  const DescriptorIndex floats(data.data(), n, dims, 32);
  DescriptorIndex coded(data.data(), n, dims, 32);
  ASSERT_TRUE(coded.UseCodes(offset.data(), step.data()));
  std::mt19937_64 rng(3);
  std::normal_distribution<float> noise(0.0f, 0.02f);
  std::uniform_int_distribution<int> pick(0, n - 1);
  int same = 0, queries = 300;
  std::vector<Neighbour> a, b, exact_a, exact_b;
  for (int j = 0; j < queries; ++j) {
    std::vector<float> q(dims);
    const int row = pick(rng);
    for (int d = 0; d < dims; ++d) q[d] = data[static_cast<size_t>(row) * dims + d] + noise(rng);
    floats.Search(q.data(), 8, 32, &a);
    coded.Search(q.data(), 8, 32, &b);
    ASSERT_EQ(a.size(), b.size());
    bool all = true;
    for (size_t i = 0; i < a.size(); ++i) {
      all = all && a[i].index == b[i].index;
      EXPECT_NEAR(a[i].distance2, b[i].distance2, 1e-4f * (1 + a[i].distance2));
    }
    // The coded search decodes its neighbours' floats exactly: the same distance to the bit.
    for (const Neighbour& x : b) {
      const auto same_row = std::find_if(a.begin(), a.end(), [&](const Neighbour& y) { return y.index == x.index; });
      if (same_row != a.end()) {
        EXPECT_EQ(same_row->distance2, x.distance2);
      }
    }
    same += all;
    // The exact search is the same search whether or not the index has codes.
    floats.Search(q.data(), 8, 0, &exact_a);
    coded.Search(q.data(), 8, 0, &exact_b);
    for (size_t i = 0; i < exact_a.size(); ++i) {
      EXPECT_EQ(exact_a[i].index, exact_b[i].index);
      EXPECT_EQ(exact_a[i].distance2, exact_b[i].distance2);
    }
  }
  EXPECT_GE(same, 0.98 * queries);
}

// The bounded search queues only the cells it can still scan; the answer (neighbours, distances
// and leaves scanned) is that of the search over every cell it meets, over several trees (one of
// 5 rows), floats and codes, for budgets from 1 leaf, k up to more rows than the budget's leaves
// hold (leaves of 1 row: the search goes on past its budget until it holds k).
TEST(DescriptorIndex, KeepingOnlyReachableCellsGivesTheFullQueuesAnswer) {
  const int dims = 8;
  std::vector<std::vector<float>> parts = {ClusteredRows(3000, dims, 40, 11), ClusteredRows(700, dims, 10, 12),
                                           ClusteredRows(5, dims, 2, 13)};
  std::vector<float> offset(dims, -2.0f), step(dims, 4.0f / 255);
  for (auto& part : parts)
    for (size_t i = 0; i < part.size(); ++i)
      part[i] = offset[i % dims] + step[i % dims] * std::round((part[i] - offset[i % dims]) / step[i % dims]);
  std::mt19937_64 rng(9);
  std::normal_distribution<float> noise(0.0f, 0.05f);
  int compared = 0;
  for (int leaf_size : {1, 4, 32}) {
    for (bool codes : {false, true}) {
      std::vector<std::unique_ptr<DescriptorIndex>> indices;
      std::vector<const DescriptorIndex*> trees;
      std::vector<int> offsets;
      int begin = 0;
      for (const auto& part : parts) {
        indices.push_back(std::make_unique<DescriptorIndex>(part.data(), static_cast<int>(part.size() / dims), dims,
                                                            leaf_size));
        if (codes) {
          ASSERT_TRUE(indices.back()->UseCodes(offset.data(), step.data()));
        }
        trees.push_back(indices.back().get());
        offsets.push_back(begin);
        begin += indices.back()->size();
      }
      for (int j = 0; j < 40; ++j) {
        std::vector<float> q(parts[0].begin() + 17 * j * dims, parts[0].begin() + (17 * j + 1) * dims);
        for (float& v : q) v += noise(rng);
        for (int max_leaves : {1, 2, 5, 32}) {
          for (int k : {1, 8, 40}) {
            std::vector<Neighbour> kept, full;
            int kept_leaves = -1, full_leaves = -1;
            DescriptorIndex::SearchJoint(trees, offsets, q.data(), k, max_leaves, &kept, &kept_leaves);
            DescriptorIndex::SearchCells(trees, offsets, q.data(), k, max_leaves, false, &full, &full_leaves);
            ASSERT_EQ(kept.size(), full.size());
            for (size_t i = 0; i < kept.size(); ++i) {
              EXPECT_EQ(kept[i].index, full[i].index);
              EXPECT_EQ(kept[i].distance2, full[i].distance2);
            }
            EXPECT_EQ(kept_leaves, full_leaves);
            ++compared;
          }
        }
      }
    }
  }
  EXPECT_EQ(compared, 3 * 2 * 40 * 4 * 3);
}

}  // namespace
}  // namespace mgps
