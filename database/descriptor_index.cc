#include "database/descriptor_index.h"

#include <algorithm>
#include <cassert>
#include <limits>
#include <queue>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mgps {
namespace {

// Fixed trip counts for the usual 8 and 16 dimensions, so that the compiler vectorizes them.
template <int kDims>
float Distance2Fixed(const float* a, const float* b) {
#if defined(__SSE2__)
  // Four lanes at a time (the float sum is reassociated; the order is fixed, so the result is
  // the same in every run).
  __m128 acc = _mm_setzero_ps();
  for (int d = 0; d < kDims; d += 4) {
    const __m128 t = _mm_sub_ps(_mm_loadu_ps(a + d), _mm_loadu_ps(b + d));
    acc = _mm_add_ps(acc, _mm_mul_ps(t, t));
  }
  alignas(16) float lanes[4];
  _mm_store_ps(lanes, acc);
  return (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
#else
  float s = 0;
  for (int d = 0; d < kDims; ++d) {
    const float t = a[d] - b[d];
    s += t * t;
  }
  return s;
#endif
}

float Distance2(const float* a, const float* b, int dims) {
  if (dims == 16) return Distance2Fixed<16>(a, b);
  if (dims == 8) return Distance2Fixed<8>(a, b);
  float s = 0;
  for (int d = 0; d < dims; ++d) {
    const float t = a[d] - b[d];
    s += t * t;
  }
  return s;
}

template <int kDims>
float BoxDistance2Fixed(const float* lo, const float* hi, const float* q) {
#if defined(__SSE2__)
  __m128 acc = _mm_setzero_ps();
  const __m128 zero = _mm_setzero_ps();
  for (int d = 0; d < kDims; d += 4) {
    const __m128 x = _mm_loadu_ps(q + d);
    const __m128 t = _mm_add_ps(_mm_max_ps(_mm_sub_ps(_mm_loadu_ps(lo + d), x), zero),
                                _mm_max_ps(_mm_sub_ps(x, _mm_loadu_ps(hi + d)), zero));
    acc = _mm_add_ps(acc, _mm_mul_ps(t, t));
  }
  alignas(16) float lanes[4];
  _mm_store_ps(lanes, acc);
  return (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
#else
  float s = 0;
  for (int d = 0; d < kDims; ++d) {
    const float t = std::max(lo[d] - q[d], 0.0f) + std::max(q[d] - hi[d], 0.0f);
    s += t * t;
  }
  return s;
#endif
}

// Inserts into best (sorted by distance, then row), keeping at most k.
void Offer(std::vector<Neighbour>* best, int k, float d2, int row) {
  auto less = [](const Neighbour& a, const Neighbour& b) {
    return a.distance2 != b.distance2 ? a.distance2 < b.distance2 : a.index < b.index;
  };
  const Neighbour n{d2, row};
  if (static_cast<int>(best->size()) == k) {
    if (!less(n, best->back())) return;
    best->pop_back();
  }
  best->insert(std::upper_bound(best->begin(), best->end(), n, less), n);
}

}  // namespace

DescriptorIndex::DescriptorIndex(const float* data, int n, int dims, int leaf_size)
    : n_(n), dims_(dims), leaf_size_(std::max(1, leaf_size)) {
  assert(n >= 0 && dims > 0);
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  nodes_.reserve(2 * (n / leaf_size_ + 1));
  if (n > 0) Build(0, n, &order, data);
  data_.resize(static_cast<size_t>(n) * dims);
  row_ = order;
  for (int i = 0; i < n; ++i) std::copy_n(data + static_cast<size_t>(order[i]) * dims, dims, &data_[static_cast<size_t>(i) * dims]);
}

int DescriptorIndex::Build(int begin, int end, std::vector<int>* order, const float* data) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back({begin, end, -1, -1});
  boxes_.resize(boxes_.size() + 2 * dims_);
  float* lo = &boxes_[static_cast<size_t>(id) * 2 * dims_];
  float* hi = lo + dims_;
  std::fill(lo, lo + dims_, std::numeric_limits<float>::max());
  std::fill(hi, hi + dims_, std::numeric_limits<float>::lowest());
  for (int i = begin; i < end; ++i) {
    const float* p = data + static_cast<size_t>((*order)[i]) * dims_;
    for (int d = 0; d < dims_; ++d) {
      lo[d] = std::min(lo[d], p[d]);
      hi[d] = std::max(hi[d], p[d]);
    }
  }
  if (end - begin <= leaf_size_) return id;
  int split = 0;
  for (int d = 1; d < dims_; ++d)
    if (hi[d] - lo[d] > hi[split] - lo[split]) split = d;
  if (!(hi[split] > lo[split])) return id;  // all rows equal: one leaf
  const int mid = begin + (end - begin) / 2;
  nodes_[id].dim = split;
  // Median by value, ties by row, so the tree depends only on the data.
  std::nth_element(order->begin() + begin, order->begin() + mid, order->begin() + end, [&](int a, int b) {
    const float va = data[static_cast<size_t>(a) * dims_ + split], vb = data[static_cast<size_t>(b) * dims_ + split];
    return va != vb ? va < vb : a < b;
  });
  nodes_[id].split = data[static_cast<size_t>((*order)[mid]) * dims_ + split];
  const int left = Build(begin, mid, order, data);
  const int right = Build(mid, end, order, data);
  nodes_[id].left = left;
  nodes_[id].right = right;
  return id;
}

float DescriptorIndex::BoxDistance2(int node, const float* q) const {
  const float* lo = &boxes_[static_cast<size_t>(node) * 2 * dims_];
  const float* hi = lo + dims_;
  if (dims_ == 16) return BoxDistance2Fixed<16>(lo, hi, q);
  if (dims_ == 8) return BoxDistance2Fixed<8>(lo, hi, q);
  float s = 0;
  for (int d = 0; d < dims_; ++d) {
    const float t = std::max(lo[d] - q[d], 0.0f) + std::max(q[d] - hi[d], 0.0f);
    s += t * t;
  }
  return s;
}

void DescriptorIndex::Search(const float* q, int k, int max_leaves, std::vector<Neighbour>* out,
                             int* leaves_scanned) const {
  SearchJoint({this}, {0}, q, k, max_leaves, out, leaves_scanned);
}

void DescriptorIndex::SearchJoint(const std::vector<const DescriptorIndex*>& trees, const std::vector<int>& offsets,
                                  const float* q, int k, int max_leaves, std::vector<Neighbour>* out,
                                  int* leaves_scanned) {
  out->clear();
  if (leaves_scanned) *leaves_scanned = 0;
  int total = 0;
  for (const DescriptorIndex* t : trees) total += t->n_;
  if (total == 0 || k <= 0) return;
  k = std::min(k, total);
  // (bound, tree, node), nearest bound first; ties by tree and node (deterministic).
  struct Entry {
    float bound;
    int tree, node;
    bool operator>(const Entry& o) const {
      return bound != o.bound ? bound > o.bound : (tree != o.tree ? tree > o.tree : node > o.node);
    }
  };
  std::vector<Entry> storage;
  storage.reserve(64);
  std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> queue(std::greater<Entry>(), std::move(storage));
  for (size_t t = 0; t < trees.size(); ++t)
    if (trees[t]->n_ > 0) queue.push({trees[t]->BoxDistance2(0, q), static_cast<int>(t), 0});
  int scanned = 0;
  auto worst = [&]() {
    return static_cast<int>(out->size()) < k ? std::numeric_limits<float>::max() : out->back().distance2;
  };
  while (!queue.empty()) {
    const Entry top = queue.top();
    queue.pop();
    if (top.bound > worst()) break;  // exact: nothing nearer remains
    if (max_leaves > 0 && scanned >= max_leaves && static_cast<int>(out->size()) >= k) break;
    const DescriptorIndex& tree = *trees[top.tree];
    int node = top.node;
    // Descend to the leaf on the query's side, queueing the other side of each split.
    while (tree.nodes_[node].left >= 0) {
      const Node& split = tree.nodes_[node];
      const bool below = q[split.dim] < split.split;
      const int near = below ? split.left : split.right, far = below ? split.right : split.left;
      const float dfar = tree.BoxDistance2(far, q);
      if (dfar <= worst()) queue.push({dfar, top.tree, far});
      node = near;
    }
    const Node& leaf = tree.nodes_[node];
    const int dims = tree.dims_;
    for (int i = leaf.begin; i < leaf.end; ++i) {
      const float d2 = Distance2(q, &tree.data_[static_cast<size_t>(i) * dims], dims);
      if (static_cast<int>(out->size()) < k || d2 <= out->back().distance2) Offer(out, k, d2, offsets[top.tree] + tree.row_[i]);
    }
    ++scanned;
  }
  if (leaves_scanned) *leaves_scanned = scanned;
}

size_t DescriptorIndex::MemoryBytes() const {
  return data_.size() * sizeof(float) + row_.size() * sizeof(int) + nodes_.size() * sizeof(Node) +
         boxes_.size() * sizeof(float);
}

}  // namespace mgps
