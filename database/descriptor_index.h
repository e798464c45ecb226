// Nearest-neighbour search over the projected descriptors of one scale group: a kd-tree whose
// leaves are small buckets of descriptors stored contiguously, searched best-bin-first (Beis and
// Lowe 1997; FLANN's priority search) with an optional budget of leaves.
//
// Exact (max_leaves = 0): the leaves are visited nearest cell first (the cell's distance
// bounded incrementally from the splits, Arya and Mount 1993, as FLANN does) until none can hold
// a point nearer than the k-th found, so the result is the exact k nearest neighbours. Bounded
// (max_leaves > 0): at most that many leaves are scanned (more only while fewer than k points
// have been seen), so a query costs about max_leaves * leaf_size distances plus a descent of
// log2(n / leaf_size) levels, whatever the size of the map; the answer is then approximate, and
// its recall against the exact search is measured (bench/locate_bench, docs/database.md).
// Deterministic: the tree depends only on the data, the search only on the tree and the query.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace mgps {

struct Neighbour {
  // Squared L2 distance.
  float distance2 = 0;
  // Row of the data the index was built on.
  int index = -1;
};

class DescriptorIndex {
 public:
  // Builds the tree over n rows of dims floats (copied: data need not outlive the index). Splits
  // each node at the median of its dimension of largest range until a node holds at most
  // leaf_size rows (>= 1).
  DescriptorIndex(const float* data, int n, int dims, int leaf_size);

  // The k nearest rows of query (dims floats), nearest first, ties by row; fewer when the index
  // holds fewer than k rows. max_leaves 0 = exact; otherwise at most that many leaves are
  // scanned once k rows have been seen. leaves_scanned, when given, gets the leaves scanned.
  void Search(const float* query, int k, int max_leaves, std::vector<Neighbour>* out,
              int* leaves_scanned = nullptr) const;

  // The same over several indices at once (one priority queue over all their leaves, so the
  // budget of leaves is shared): rows are numbered as offsets[t] + the row of trees[t].
  static void SearchJoint(const std::vector<const DescriptorIndex*>& trees, const std::vector<int>& offsets,
                          const float* query, int k, int max_leaves, std::vector<Neighbour>* out,
                          int* leaves_scanned = nullptr);

  // SearchJoint's search. keep_reachable: a bounded search queues only the cells it can still
  // scan (SearchJoint's way); false: every cell it meets (the same answer, tests compare them).
  static void SearchCells(const std::vector<const DescriptorIndex*>& trees, const std::vector<int>& offsets,
                          const float* query, int k, int max_leaves, bool keep_reachable,
                          std::vector<Neighbour>* out, int* leaves_scanned);

  // Declares the rows uint8 codes of a per-dimension grid, value = offset[d] + step[d] * code
  // (as a uint8 database decodes its descriptors): a bounded search (max_leaves > 0) then scans
  // each leaf's codes, a quarter of the bytes of its floats, so that a map several times the
  // caches' size costs little more per leaf than a small one. The leaves are ranked by sum_d
  // step_d^2 (u_d - code_d)^2 of the query's grid coordinates u (the float distance but for
  // rounding); the k found are then given their float distances and sorted by them, so that
  // the answer is in the same terms as the exact search's. The exact search keeps the floats. Returns false (and changes nothing) when a row is off the
  // grid or a step is not positive.
  bool UseCodes(const float* offset, const float* step);

  bool has_codes() const { return !codes_.empty(); }

  int size() const { return n_; }
  int dims() const { return dims_; }
  // Bytes held (descriptors, row ids and nodes).
  size_t MemoryBytes() const;

 private:
  struct Node {
    // Leaf: rows [begin, end) of the reordered data; internal: children left, right (-1 at
    // leaves), split at value `split` of dimension `dim` (left below, right at or above).
    int begin = 0, end = 0;
    int left = -1, right = -1;
    int dim = 0;
    float split = 0;
  };
  // A node as the search reads it, 8 bytes. Internal: the split value and the right child (the
  // left child is the next node); leaf: its rows [begin, end), the end stored as -1 - end.
  struct Split {
    union {
      float value;
      int begin;
    };
    int right = -1;
    bool leaf() const { return right < 0; }
    int end() const { return -1 - right; }
  };
  int Build(int begin, int end, std::vector<int>* order, const float* data);

  int n_ = 0;
  int dims_ = 0;
  int leaf_size_ = 1;
  // Rows in leaf order, and the original row of each.
  std::vector<float> data_;
  std::vector<int> row_;
  std::vector<Node> nodes_;          // while building
  std::vector<Split> splits_;        // per node, for the search
  std::vector<uint16_t> split_dim_;  // per node: its split dimension
  // UseCodes: the rows' codes in leaf order, the grid and the weights step^2.
  std::vector<uint8_t> codes_;
  std::vector<float> code_offset_, code_step_, code_weight_;
  // Per node while building: dims lower bounds then dims upper bounds of its rows (empty after).
  std::vector<float> boxes_;
};

}  // namespace mgps
