#include "mapping/match_graph.h"

#include <algorithm>
#include <cstdlib>
#include <numeric>
#include <queue>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace mgps {

DisjointSets::DisjointSets(int n) : parent_(n), rank_(n, 0) {
  std::iota(parent_.begin(), parent_.end(), 0);
}

int DisjointSets::Find(int a) {
  while (parent_[a] != a) {
    parent_[a] = parent_[parent_[a]];
    a = parent_[a];
  }
  return a;
}

bool DisjointSets::Union(int a, int b) {
  a = Find(a);
  b = Find(b);
  if (a == b) return false;
  if (rank_[a] < rank_[b]) std::swap(a, b);
  parent_[b] = a;
  if (rank_[a] == rank_[b]) ++rank_[a];
  return true;
}

MatchGraph MatchGraph::Build(const std::vector<FrameId>& frames,
                             const std::vector<const FramePair*>& pairs) {
  MatchGraph g;
  g.frames = frames;
  for (size_t k = 0; k < frames.size(); ++k) g.node_of[frames[k]] = static_cast<int>(k);
  const int n = static_cast<int>(frames.size());
  DisjointSets sets(n);
  std::vector<bool> has_edge(n, false);
  for (const FramePair* p : pairs) {
    auto a = g.node_of.find(p->i), b = g.node_of.find(p->j);
    if (a == g.node_of.end() || b == g.node_of.end()) continue;
    g.edges.push_back(p);
    sets.Union(a->second, b->second);
    has_edge[a->second] = has_edge[b->second] = true;
  }
  // Number components by size, largest first; ties by first frame.
  std::unordered_map<int, int> size_of_root;
  for (int k = 0; k < n; ++k)
    if (has_edge[k]) ++size_of_root[sets.Find(k)];
  std::vector<std::pair<int, int>> roots;  // (-size, first node)
  std::unordered_map<int, int> first_of_root;
  for (int k = 0; k < n; ++k) {
    if (!has_edge[k]) continue;
    const int r = sets.Find(k);
    if (!first_of_root.count(r)) {
      first_of_root[r] = k;
      roots.emplace_back(-size_of_root[r], k);
    }
  }
  std::sort(roots.begin(), roots.end());
  std::unordered_map<int, int> id_of_root;
  for (size_t c = 0; c < roots.size(); ++c) id_of_root[sets.Find(roots[c].second)] = static_cast<int>(c);
  g.component.assign(n, -1);
  for (int k = 0; k < n; ++k)
    if (has_edge[k]) g.component[k] = id_of_root[sets.Find(k)];
  g.num_components = static_cast<int>(roots.size());
  return g;
}

std::vector<FrameId> MatchGraph::ComponentFrames(int c) const {
  std::vector<FrameId> out;
  for (size_t k = 0; k < frames.size(); ++k)
    if (component[k] == c) out.push_back(frames[k]);
  return out;
}

std::vector<size_t> FindBridges(const MatchGraph& graph) {
  const int n = static_cast<int>(graph.frames.size());
  std::vector<std::vector<std::pair<int, size_t>>> adjacent(n);  // (other node, edge)
  for (size_t e = 0; e < graph.edges.size(); ++e) {
    const int a = graph.node_of.at(graph.edges[e]->i), b = graph.node_of.at(graph.edges[e]->j);
    adjacent[a].emplace_back(b, e);
    adjacent[b].emplace_back(a, e);
  }
  // Tarjan's bridge finding, iterative (a sweep of 100k frames is a deep path): an edge to a
  // child is a bridge when nothing below the child reaches back above it.
  const size_t kNone = static_cast<size_t>(-1);
  std::vector<int> order(n, -1), low(n, 0);
  std::vector<size_t> bridges;
  struct Visit {
    int node;
    size_t via;   // edge from the parent
    size_t next;  // next adjacency to look at
  };
  int counter = 0;
  for (int root = 0; root < n; ++root) {
    if (order[root] >= 0 || adjacent[root].empty()) continue;
    std::vector<Visit> stack{{root, kNone, 0}};
    order[root] = low[root] = counter++;
    while (!stack.empty()) {
      Visit& v = stack.back();
      if (v.next < adjacent[v.node].size()) {
        const auto [other, e] = adjacent[v.node][v.next++];
        if (e == v.via) continue;
        if (order[other] < 0) {
          order[other] = low[other] = counter++;
          stack.push_back({other, e, 0});
        } else {
          low[v.node] = std::min(low[v.node], order[other]);
        }
      } else {
        const Visit done = v;
        stack.pop_back();
        if (!stack.empty()) {
          const int parent = stack.back().node;
          low[parent] = std::min(low[parent], low[done.node]);
          if (low[done.node] > order[parent]) bridges.push_back(done.via);
        }
      }
    }
  }
  std::sort(bridges.begin(), bridges.end());
  return bridges;
}

std::vector<int> TwoEdgeConnectedPieces(const MatchGraph& graph, const std::vector<size_t>& bridges, int* count) {
  std::vector<const FramePair*> kept;
  size_t b = 0;
  for (size_t e = 0; e < graph.edges.size(); ++e) {
    if (b < bridges.size() && bridges[b] == e) {
      ++b;
      continue;
    }
    kept.push_back(graph.edges[e]);
  }
  const MatchGraph inner = MatchGraph::Build(graph.frames, kept);
  std::vector<int> piece = inner.component;
  int next = inner.num_components;
  for (int& c : piece)
    if (c < 0) c = next++;
  if (count) *count = next;
  return piece;
}

std::vector<FramePose> ChainPoses(const MatchGraph& graph) {
  const int n = static_cast<int>(graph.frames.size());
  std::vector<const FramePair*> order = graph.edges;
  std::stable_sort(order.begin(), order.end(), [](const FramePair* a, const FramePair* b) {
    // Sequential pairs first: the chain follows the path, loops only join what it cannot.
    if (a->kind != b->kind) return a->kind == PairKind::kSequential;
    if (a->inliers() != b->inliers()) return a->inliers() > b->inliers();
    return std::abs(a->j - a->i) < std::abs(b->j - b->i);
  });
  // Kruskal: the maximum spanning forest.
  DisjointSets sets(n);
  std::vector<std::vector<const FramePair*>> tree(n);
  for (const FramePair* p : order) {
    const int a = graph.node_of.at(p->i), b = graph.node_of.at(p->j);
    if (sets.Union(a, b)) {
      tree[a].push_back(p);
      tree[b].push_back(p);
    }
  }
  std::vector<bool> posed(n, false);
  std::vector<Rigid2> pose(n);
  for (int root = 0; root < n; ++root) {
    if (posed[root] || graph.component[root] < 0) continue;
    posed[root] = true;
    pose[root] = Rigid2::Identity();
    std::queue<int> todo;
    todo.push(root);
    while (!todo.empty()) {
      const int a = todo.front();
      todo.pop();
      for (const FramePair* p : tree[a]) {
        const int i = graph.node_of.at(p->i), j = graph.node_of.at(p->j);
        const int other = (i == a) ? j : i;
        if (posed[other]) continue;
        // map_from_j = map_from_i * i_from_j, and the reverse.
        pose[other] = (i == a) ? pose[a] * p->j_from_i.Inverse() : pose[a] * p->j_from_i;
        posed[other] = true;
        todo.push(other);
      }
    }
  }
  std::vector<FramePose> out;
  for (int k = 0; k < n; ++k) {
    if (!posed[k]) continue;
    FramePose p;
    p.index = graph.frames[k];
    p.map_from_frame = pose[k];
    p.component = graph.component[k];
    out.push_back(p);
  }
  return out;
}

std::unordered_map<FrameId, FramePose> PoseMap(const std::vector<FramePose>& poses) {
  std::unordered_map<FrameId, FramePose> m;
  for (const FramePose& p : poses) m[p.index] = p;
  return m;
}

std::vector<FramePose> RelaxPoses(const std::vector<FramePose>& poses, const std::vector<const FramePair*>& pairs,
                                  int points_per_pair, int iterations) {
  std::vector<FramePose> out = poses;
  std::unordered_map<FrameId, int> at;
  for (size_t k = 0; k < out.size(); ++k) at[out[k].index] = static_cast<int>(k);
  struct Edge {
    int a, b;
    const FramePair* pair;
  };
  std::vector<Edge> edges;
  const int n = static_cast<int>(out.size());
  DisjointSets parts(n);
  std::vector<bool> touched(n, false);
  for (const FramePair* p : pairs) {
    auto a = at.find(p->i), b = at.find(p->j);
    if (a == at.end() || b == at.end() || a->second == b->second || p->correspondences.empty()) continue;
    edges.push_back({a->second, b->second, p});
    parts.Union(a->second, b->second);
    touched[a->second] = touched[b->second] = true;
  }
  if (edges.empty() || points_per_pair < 1) return out;
  std::vector<bool> gauge(n, false);
  {
    std::unordered_map<int, bool> seen;
    for (int k = 0; k < n; ++k)
      if (touched[k] && !seen[parts.Find(k)]) seen[parts.Find(k)] = gauge[k] = true;
  }
  auto perp = [](const Eigen::Vector2d& v) { return Eigen::Vector2d(-v.y(), v.x()); };
  for (int it = 0; it < iterations; ++it) {
    std::vector<Eigen::Triplet<double>> triplets;
    Eigen::VectorXd g = Eigen::VectorXd::Zero(3 * n);
    for (const Edge& e : edges) {
      const Rigid2& ta = out[e.a].map_from_frame;
      const Rigid2& tb = out[e.b].map_from_frame;
      Eigen::Matrix<double, 6, 6> h = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> r6 = Eigen::Matrix<double, 6, 1>::Zero();
      const std::vector<Correspondence>& c = e.pair->correspondences;
      const int m = std::min<int>(points_per_pair, static_cast<int>(c.size()));
      for (int q = 0; q < m; ++q) {
        const Correspondence& x = c[static_cast<size_t>(q) * c.size() / m];
        const Eigen::Vector2d pa = ta * x.in_i.cast<double>(), pb = tb * x.in_j.cast<double>();
        const Eigen::Vector2d r = pa - pb;
        Eigen::Matrix<double, 2, 6> j;
        j << 1, 0, perp(pa - ta.t).x(), -1, 0, -perp(pb - tb.t).x(),  //
            0, 1, perp(pa - ta.t).y(), 0, -1, -perp(pb - tb.t).y();
        h += j.transpose() * j;
        r6 += j.transpose() * r;
      }
      const int idx[2] = {e.a, e.b};
      for (int u = 0; u < 2; ++u) {
        for (int d = 0; d < 3; ++d) g[3 * idx[u] + d] += r6[3 * u + d];
        for (int v = 0; v < 2; ++v)
          for (int d = 0; d < 3; ++d)
            for (int f = 0; f < 3; ++f) triplets.emplace_back(3 * idx[u] + d, 3 * idx[v] + f, h(3 * u + d, 3 * v + f));
      }
    }
    // The gauge and the untouched frames stay; a small damping keeps the system definite.
    for (int k = 0; k < n; ++k)
      for (int d = 0; d < 3; ++d) triplets.emplace_back(3 * k + d, 3 * k + d, gauge[k] || !touched[k] ? 1e12 : 1e-9);
    Eigen::SparseMatrix<double> hm(3 * n, 3 * n);
    hm.setFromTriplets(triplets.begin(), triplets.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(hm);
    if (solver.info() != Eigen::Success) return out;
    const Eigen::VectorXd dx = solver.solve(-g);
    if (solver.info() != Eigen::Success || !dx.allFinite()) return out;
    for (int k = 0; k < n; ++k) {
      if (gauge[k] || !touched[k]) continue;
      Rigid2& t = out[k].map_from_frame;
      t = Rigid2(t.theta + dx[3 * k + 2], t.t.x() + dx[3 * k], t.t.y() + dx[3 * k + 1]);
    }
  }
  return out;
}

}  // namespace mgps
