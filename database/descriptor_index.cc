#include "database/descriptor_index.h"

#include <algorithm>
#include <cassert>
#include <limits>
#include <queue>

namespace mgps {
namespace {

float Distance2(const float* a, const float* b, int dims) {
  float s = 0;
  for (int d = 0; d < dims; ++d) {
    const float t = a[d] - b[d];
    s += t * t;
  }
  return s;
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
  // Median by value, ties by row, so the tree depends only on the data.
  std::nth_element(order->begin() + begin, order->begin() + mid, order->begin() + end, [&](int a, int b) {
    const float va = data[static_cast<size_t>(a) * dims_ + split], vb = data[static_cast<size_t>(b) * dims_ + split];
    return va != vb ? va < vb : a < b;
  });
  const int left = Build(begin, mid, order, data);
  const int right = Build(mid, end, order, data);
  nodes_[id].left = left;
  nodes_[id].right = right;
  return id;
}

float DescriptorIndex::BoxDistance2(int node, const float* q) const {
  const float* lo = &boxes_[static_cast<size_t>(node) * 2 * dims_];
  const float* hi = lo + dims_;
  float s = 0;
  for (int d = 0; d < dims_; ++d) {
    const float t = q[d] < lo[d] ? lo[d] - q[d] : (q[d] > hi[d] ? q[d] - hi[d] : 0.0f);
    s += t * t;
  }
  return s;
}

void DescriptorIndex::Search(const float* q, int k, int max_leaves, std::vector<Neighbour>* out,
                             int* leaves_scanned) const {
  out->clear();
  if (leaves_scanned) *leaves_scanned = 0;
  if (n_ == 0 || k <= 0) return;
  k = std::min(k, n_);
  using Entry = std::pair<float, int>;  // (bound, node), nearest bound first
  std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> queue;
  queue.push({BoxDistance2(0, q), 0});
  int scanned = 0;
  auto worst = [&]() {
    return static_cast<int>(out->size()) < k ? std::numeric_limits<float>::max() : out->back().distance2;
  };
  while (!queue.empty()) {
    const Entry top = queue.top();
    queue.pop();
    if (top.first > worst()) break;  // exact: nothing nearer remains
    if (max_leaves > 0 && scanned >= max_leaves && static_cast<int>(out->size()) >= k) break;
    int node = top.second;
    // Descend to the leaf on the query's side, queueing the other side of each split.
    while (nodes_[node].left >= 0) {
      const int a = nodes_[node].left, b = nodes_[node].right;
      const float da = BoxDistance2(a, q), db = BoxDistance2(b, q);
      const int near = da <= db ? a : b, far = da <= db ? b : a;
      const float dfar = da <= db ? db : da;
      if (dfar <= worst()) queue.push({dfar, far});
      node = near;
    }
    const Node& leaf = nodes_[node];
    for (int i = leaf.begin; i < leaf.end; ++i) {
      const float d2 = Distance2(q, &data_[static_cast<size_t>(i) * dims_], dims_);
      if (static_cast<int>(out->size()) < k || d2 <= out->back().distance2) Offer(out, k, d2, row_[i]);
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
