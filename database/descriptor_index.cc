#include "database/descriptor_index.h"

#include <algorithm>
#include <cmath>
#include <cassert>
#include <limits>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mgps {
namespace {

#if defined(__SSE2__)
// The sum of acc's four lanes, (l0 + l1) + (l2 + l3) (the same result in every run), in
// registers: a store and four loads of the lanes stalled on the store's forwarding.
inline float SumOfLanes(__m128 acc) {
  const __m128 pairs = _mm_add_ps(acc, _mm_shuffle_ps(acc, acc, _MM_SHUFFLE(2, 3, 0, 1)));
  return _mm_cvtss_f32(_mm_add_ss(pairs, _mm_movehl_ps(pairs, pairs)));
}
#endif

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
  return SumOfLanes(acc);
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

// sum_d w_d (u_d - c_d)^2 over uint8 codes c, fixed trip counts for 8 and 16 dimensions.
template <int kDims>
float CodeDistance2Fixed(const float* u, const float* w, const uint8_t* c) {
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  __m128 acc = _mm_setzero_ps();
  for (int d = 0; d < kDims; d += 8) {
    const __m128i bytes = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(c + d));
    const __m128i words = _mm_unpacklo_epi8(bytes, zero);
    const __m128 lo = _mm_cvtepi32_ps(_mm_unpacklo_epi16(words, zero));
    const __m128 hi = _mm_cvtepi32_ps(_mm_unpackhi_epi16(words, zero));
    const __m128 tl = _mm_sub_ps(_mm_loadu_ps(u + d), lo), th = _mm_sub_ps(_mm_loadu_ps(u + d + 4), hi);
    acc = _mm_add_ps(acc, _mm_mul_ps(_mm_mul_ps(tl, tl), _mm_loadu_ps(w + d)));
    acc = _mm_add_ps(acc, _mm_mul_ps(_mm_mul_ps(th, th), _mm_loadu_ps(w + d + 4)));
  }
  return SumOfLanes(acc);
#else
  float s = 0;
  for (int d = 0; d < kDims; ++d) {
    const float t = u[d] - c[d];
    s += w[d] * t * t;
  }
  return s;
#endif
}

float CodeDistance2(const float* u, const float* w, const uint8_t* c, int dims) {
  if (dims == 16) return CodeDistance2Fixed<16>(u, w, c);
  if (dims == 8) return CodeDistance2Fixed<8>(u, w, c);
  float s = 0;
  for (int d = 0; d < dims; ++d) {
    const float t = u[d] - c[d];
    s += w[d] * t * t;
  }
  return s;
}

// Inserts into best (sorted by distance, then row), keeping at most k. With `where`, the same
// insertion in it (the tree and leaf-order position of each row kept).
void Offer(std::vector<Neighbour>* best, int k, float d2, int row, std::vector<std::pair<int, int>>* where = nullptr,
           std::pair<int, int> at = {}) {
  auto less = [](const Neighbour& a, const Neighbour& b) {
    return a.distance2 != b.distance2 ? a.distance2 < b.distance2 : a.index < b.index;
  };
  const Neighbour n{d2, row};
  if (static_cast<int>(best->size()) == k) {
    if (!less(n, best->back())) return;
    best->pop_back();
    if (where) where->pop_back();
  }
  const auto it = std::upper_bound(best->begin(), best->end(), n, less);
  if (where) where->insert(where->begin() + (it - best->begin()), at);
  best->insert(it, n);
}

}  // namespace

DescriptorIndex::DescriptorIndex(const float* data, int n, int dims, int leaf_size)
    : n_(n), dims_(dims), leaf_size_(std::max(1, leaf_size)) {
  assert(n >= 0 && dims > 0);
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  nodes_.reserve(2 * (n / leaf_size_ + 1));
  if (n > 0) Build(0, n, &order, data);
  // The search's view of the nodes, 8 bytes each plus 2 of dimension (Node, 24 bytes, only
  // builds the tree), so that more of a large map's tree stays in the caches and a leaf's rows
  // are read where the descent ends: in preorder a node's left child is the next node.
  splits_.resize(nodes_.size());
  split_dim_.resize(nodes_.size());
  for (size_t i = 0; i < nodes_.size(); ++i) {
    assert(nodes_[i].left < 0 || nodes_[i].left == static_cast<int>(i) + 1);
    if (nodes_[i].left < 0) {
      splits_[i].begin = nodes_[i].begin;
      splits_[i].right = -1 - nodes_[i].end;
    } else {
      splits_[i].value = nodes_[i].split;
      splits_[i].right = nodes_[i].right;
    }
    split_dim_[i] = static_cast<uint16_t>(nodes_[i].dim);
  }
  nodes_.clear();
  nodes_.shrink_to_fit();
  // The boxes only choose the splits; the search bounds cells by the splits themselves.
  boxes_.clear();
  boxes_.shrink_to_fit();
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

bool DescriptorIndex::UseCodes(const float* offset, const float* step) {
  std::vector<uint8_t> codes(data_.size());
  for (int d = 0; d < dims_; ++d)
    if (!(step[d] > 0)) return false;
  for (size_t i = 0; i < data_.size(); ++i) {
    const int d = static_cast<int>(i % dims_);
    const float q = std::round((data_[i] - offset[d]) / step[d]);
    if (!(q >= 0 && q <= 255) || offset[d] + step[d] * q != data_[i]) return false;
    codes[i] = static_cast<uint8_t>(q);
  }
  codes_ = std::move(codes);
  code_offset_.assign(offset, offset + dims_);
  code_step_.assign(step, step + dims_);
  code_weight_.resize(dims_);
  for (int d = 0; d < dims_; ++d) code_weight_[d] = step[d] * step[d];
  return true;
}

void DescriptorIndex::Search(const float* q, int k, int max_leaves, std::vector<Neighbour>* out,
                             int* leaves_scanned) const {
  SearchJoint({this}, {0}, q, k, max_leaves, out, leaves_scanned);
}

void DescriptorIndex::SearchJoint(const std::vector<const DescriptorIndex*>& trees, const std::vector<int>& offsets,
                                  const float* q, int k, int max_leaves, std::vector<Neighbour>* out,
                                  int* leaves_scanned) {
  SearchCells(trees, offsets, q, k, max_leaves, true, out, leaves_scanned);
}

void DescriptorIndex::SearchCells(const std::vector<const DescriptorIndex*>& trees, const std::vector<int>& offsets,
                                  const float* q, int k, int max_leaves, bool keep_reachable,
                                  std::vector<Neighbour>* out, int* leaves_scanned) {
  out->clear();
  if (leaves_scanned) *leaves_scanned = 0;
  int total = 0;
  for (const DescriptorIndex* t : trees) total += t->n_;
  if (total == 0 || k <= 0) return;
  k = std::min(k, total);
  const int dims = trees[0]->dims_;
  // A queued cell: its lower bound (the squared distance from the query to the cell, Arya and
  // Mount's incremental form: the sum of the per-dimension offsets), tree and node; nearest
  // bound first, ties by tree and node. Its offsets are those of the cell it was queued from
  // (dims floats kept at `at` of the pool, written once per descent) but in dimension `dim`
  // (-1: none), where it is `value`.
  struct Entry {
    float bound;
    int tree, node;
    int dim;
    float value;
    uint32_t at;
    bool operator>(const Entry& o) const {
      return bound != o.bound ? bound > o.bound : (tree != o.tree ? tree > o.tree : node > o.node);
    }
  };
  std::vector<float> pool;
  pool.reserve(static_cast<size_t>(dims) * 64);
  // The queue, nearest first. With keep_reachable, a bounded search keeps only the cells that
  // it can still pop: once it holds k rows it stops after max_leaves leaves, so of the cells
  // queued then at most the max_leaves - scanned nearest are ever popped. The others are
  // dropped, and the cells popped, in the same order, are those of
  // the whole queue. Before it holds k rows every cell is kept. The bounded queue is a sorted
  // array popped from its front (a few dozen cells); the exact search's, of thousands, a heap.
  const bool bounded = keep_reachable && max_leaves > 0;
  std::vector<Entry> queue;
  queue.reserve(64);
  size_t head = 0;  // bounded: queue[head, end) are queued, nearest first
  const auto nearer = [](const Entry& a, const Entry& b) { return b > a; };
  const auto farther = [](const Entry& a, const Entry& b) { return a > b; };
  int scanned = 0;
  auto push = [&](const Entry& e) {
    if (bounded && static_cast<int>(out->size()) >= k) {
      // The cell being descended is not counted yet: one more than can be popped.
      const size_t reachable = static_cast<size_t>(std::max(max_leaves - scanned, 1));
      if (queue.size() - head > reachable) queue.resize(head + reachable);
      if (queue.size() - head == reachable) {
        if (!(queue.back() > e)) return;
        queue.pop_back();
      }
    }
    if (bounded) {
      queue.insert(std::upper_bound(queue.begin() + head, queue.end(), e, nearer), e);
    } else {
      queue.push_back(e);
      std::push_heap(queue.begin(), queue.end(), farther);
    }
  };
  auto pop = [&]() {
    if (bounded) return queue[head++];
    std::pop_heap(queue.begin(), queue.end(), farther);
    const Entry top = queue.back();
    queue.pop_back();
    return top;
  };
  pool.assign(dims, 0.0f);  // the roots' offsets at 0: the query lies inside every root cell
  for (size_t t = 0; t < trees.size(); ++t)
    if (trees[t]->n_ > 0) push({0.0f, static_cast<int>(t), 0, -1, 0.0f, 0});
  std::vector<float> offset(dims);
  // A bounded search over coded trees of one grid scans the codes (UseCodes).
  bool coded = max_leaves > 0;
  for (const DescriptorIndex* t : trees)
    coded = coded && t->has_codes() && t->code_offset_ == trees[0]->code_offset_ &&
            t->code_step_ == trees[0]->code_step_;
  std::vector<float> grid_query;
  if (coded) {
    grid_query.resize(dims);
    for (int d = 0; d < dims; ++d) grid_query[d] = (q[d] - trees[0]->code_offset_[d]) / trees[0]->code_step_[d];
  }
  auto worst = [&]() {
    return static_cast<int>(out->size()) < k ? std::numeric_limits<float>::max() : out->back().distance2;
  };
  std::vector<std::pair<int, int>> found_at;  // coded: tree and leaf-order position of each found
  // Descends from a popped cell to the leaf on the query's side, queueing the other side of
  // each split with its bound (the query's offset in the split dimension becomes its distance
  // to the split); returns the leaf.
  auto descend = [&](const Entry& top) {
    const DescriptorIndex& tree = *trees[top.tree];
    std::copy_n(&pool[top.at], dims, offset.data());
    if (top.dim >= 0) offset[top.dim] = top.value;
    // This cell's offsets, the base of every cell queued on the way down.
    const uint32_t base = static_cast<uint32_t>(pool.size());
    pool.insert(pool.end(), offset.begin(), offset.end());
    const float bound = top.bound;
    int node = top.node;
    while (!tree.splits_[node].leaf()) {
      const Split& split = tree.splits_[node];
      const int dim = tree.split_dim_[node];
      const float diff = q[dim] - split.value;
      const int near = diff < 0 ? node + 1 : split.right, far = diff < 0 ? split.right : node + 1;
      const float far_bound = bound - offset[dim] * offset[dim] + diff * diff;
      if (far_bound <= worst()) push({far_bound, top.tree, far, dim, std::abs(diff), base});
      node = near;
    }
    return node;
  };
  auto scan = [&](const Entry& top, int node) {
    const DescriptorIndex& tree = *trees[top.tree];
    const Split& leaf = tree.splits_[node];
    for (int i = leaf.begin, end = leaf.end(); i < end; ++i) {
      const float d2 = coded ? CodeDistance2(grid_query.data(), tree.code_weight_.data(),
                                             &tree.codes_[static_cast<size_t>(i) * dims], dims)
                             : Distance2(q, &tree.data_[static_cast<size_t>(i) * dims], dims);
      if (static_cast<int>(out->size()) < k || d2 <= out->back().distance2)
        Offer(out, k, d2, offsets[top.tree] + tree.row_[i], coded ? &found_at : nullptr, {top.tree, i});
    }
    ++scanned;
  };
  auto stop = [&](const Entry& top) {
    return top.bound > worst() ||  // exact: nothing nearer remains
           (max_leaves > 0 && scanned >= max_leaves && static_cast<int>(out->size()) >= k);
  };
  // The bounded search pops and descends the next cell before it scans this one's leaf, whose
  // rows it has asked the caches for, so that their arrival overlaps the descent. The cells
  // popped and the rows scanned are the same: the descent's pushes see the bound of before the
  // scan, so they queue more cells, never fewer, and a cell the scan's rows rule out is one
  // that stop() ends the search at, in either order.
  if (queue.size() > head) {
    Entry top = pop();
    int leaf = descend(top);
    while (true) {
      Entry next{};
      int next_leaf = -1;
      if (bounded) {
#if defined(__SSE2__)
        const DescriptorIndex& tree = *trees[top.tree];
        const Split& cell = tree.splits_[leaf];
        const char* first = coded ? reinterpret_cast<const char*>(&tree.codes_[static_cast<size_t>(cell.begin) * dims])
                                  : reinterpret_cast<const char*>(&tree.data_[static_cast<size_t>(cell.begin) * dims]);
        const size_t bytes = static_cast<size_t>(cell.end() - cell.begin) * dims * (coded ? 1 : sizeof(float));
        for (size_t at = 0; at < bytes; at += 64) _mm_prefetch(first + at, _MM_HINT_T0);
#endif
        if (queue.size() > head) {
          next = pop();
          next_leaf = descend(next);
        }
      }
      scan(top, leaf);
      if (!bounded) {
        if (queue.size() <= head) break;
        next = pop();
        if (stop(next)) break;
        next_leaf = descend(next);
      } else if (next_leaf < 0 || stop(next)) {
        break;
      }
      top = next;
      leaf = next_leaf;
    }
  }
  if (coded) {
    // The float distances of the k found, nearest first (ties by row), as the exact search's.
    // The floats are offset + step * code exactly (UseCodes checks it), so they are decoded
    // from the codes just scanned rather than read from the floats, a miss each in a large map.
    std::vector<float> decoded(dims);
    for (size_t f = 0; f < out->size(); ++f) {
      const DescriptorIndex& tree = *trees[found_at[f].first];
      const uint8_t* code = &tree.codes_[static_cast<size_t>(found_at[f].second) * dims];
      for (int d = 0; d < dims; ++d) decoded[d] = tree.code_offset_[d] + tree.code_step_[d] * code[d];
      (*out)[f].distance2 = Distance2(q, decoded.data(), dims);
    }
    std::sort(out->begin(), out->end(), [](const Neighbour& a, const Neighbour& b) {
      return a.distance2 != b.distance2 ? a.distance2 < b.distance2 : a.index < b.index;
    });
  }
  if (leaves_scanned) *leaves_scanned = scanned;
}

size_t DescriptorIndex::MemoryBytes() const {
  return data_.size() * sizeof(float) + row_.size() * sizeof(int) + nodes_.size() * sizeof(Node) +
         splits_.size() * sizeof(Split) + split_dim_.size() * sizeof(uint16_t) +
         boxes_.size() * sizeof(float) + codes_.size();
}

}  // namespace mgps
