// The match graph: frames are nodes, verified pairs are edges. Gives connected components and a
// chained first estimate of every frame's pose from a maximum spanning tree.
#pragma once

#include <unordered_map>
#include <vector>

#include "mapping/pairs.h"
#include "datasets/pose_table.h"

namespace mgps {

// Union-find over dense ids [0, n).
class DisjointSets {
 public:
  explicit DisjointSets(int n);
  int Find(int a);
  // Returns true if a and b were in different sets.
  bool Union(int a, int b);

 private:
  std::vector<int> parent_;
  std::vector<int> rank_;
};

struct MatchGraph {
  // Frames in capture order (the node ids are positions in this list).
  std::vector<FrameId> frames;
  std::unordered_map<FrameId, int> node_of;
  // Edges: pointers into the caller's pairs (which must outlive the graph).
  std::vector<const FramePair*> edges;
  // Component of each node, numbered by size (0 = largest), -1 for a frame with no edge.
  std::vector<int> component;
  int num_components = 0;

  // Builds the graph; pairs naming frames not in `frames` are ignored.
  static MatchGraph Build(const std::vector<FrameId>& frames,
                          const std::vector<const FramePair*>& pairs);
  // Frames of a component in capture order.
  std::vector<FrameId> ComponentFrames(int c) const;
};

// Bridges of the graph: positions in graph.edges of the edges whose removal splits their
// component (no cycle checks them). Ascending.
std::vector<size_t> FindBridges(const MatchGraph& graph);

// The pieces that hold together without the bridges (the 2-edge-connected components): a piece
// id per node, numbered by size (0 = the largest), ties by first frame; then each frame without
// an edge as a piece of its own. `count` gets the number of pieces.
std::vector<int> TwoEdgeConnectedPieces(const MatchGraph& graph, const std::vector<size_t>& bridges,
                                        int* count = nullptr);

// Chains poses through a maximum spanning tree of the graph (sequential pairs before loop pairs,
// then by inlier count, ties to the pair closest in sequence), each component rooted at its first frame with the identity pose.
// Frames without any edge get no pose. Returned in capture order with component set.
std::vector<FramePose> ChainPoses(const MatchGraph& graph);

// Least-squares relaxation of poses over pairs: a rigid pose graph on point correspondences (up
// to `points_per_pair` of each pair's, evenly spread over its list), no robust loss (the pairs
// are verified), `iterations` Gauss-Newton steps, each one sparse solve (Eigen SimplicialLDLT).
// The first frame (in `poses` order) of each part connected by the pairs keeps its pose (the
// gauge); frames no pair touches keep theirs, and every field but map_from_frame is kept.
// Chained poses drift along the spanning tree; relaxed ones spread the loops' evidence over the
// graph, so predictions across long chains (far ends of long sweeps) come out right.
std::vector<FramePose> RelaxPoses(const std::vector<FramePose>& poses, const std::vector<const FramePair*>& pairs,
                                  int points_per_pair = 8, int iterations = 3);

// Lookup of poses by frame id.
std::unordered_map<FrameId, FramePose> PoseMap(const std::vector<FramePose>& poses);

}  // namespace mgps
