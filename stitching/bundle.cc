#include "stitching/bundle.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <unordered_map>

#include <ceres/ceres.h>

#include "core/error.h"
#include "core/options.h"
#include "core/parallel.h"
#include "mapping/match_graph.h"
#include "stitching/pose_cost.h"

namespace mgps {

bool BundleOptions::Check() const {
  if (loss != "cauchy" && loss != "huber" && loss != "none")
    return OptionError("optimize: loss must be cauchy, huber or none");
  if (!(loss_scale > 0)) return OptionError("optimize: loss-scale must be positive");
  if (!(scale_prior > 0)) return OptionError("optimize: scale-prior must be positive");
  if (!(max_pair_rms > 0)) return OptionError("optimize: max-pair-rms must be positive");
  if (rejection_rounds < 0 || max_iterations < 1 || threads < 0)
    return OptionError("optimize: rejection-rounds and threads must be >= 0, max-iterations >= 1");
  if (!(function_tolerance > 0)) return OptionError("optimize: function-tolerance must be positive");
  return true;
}

double PairRms(const FramePair& pair, const Sim2& map_from_i, const Sim2& map_from_j) {
  if (pair.correspondences.empty()) return 0.0;
  double sum2 = 0;
  for (const Correspondence& c : pair.correspondences)
    sum2 += (map_from_i * c.in_i.cast<double>() - map_from_j * c.in_j.cast<double>()).squaredNorm();
  return std::sqrt(sum2 / pair.correspondences.size());
}

namespace {

struct NodeBlock {
  double t[2];
  double theta;
  double log_s;
};

ceres::LossFunction* MakeLoss(const BundleOptions& o) {
  if (o.loss == "cauchy") return new ceres::CauchyLoss(o.loss_scale);
  if (o.loss == "huber") return new ceres::HuberLoss(o.loss_scale);
  return nullptr;
}

// One Ceres solve over the kept pairs; updates blocks in place.
void SolveOnce(const BundleSetup& setup, const std::vector<bool>& keep,
               const std::set<FrameId>& constant, const BundleOptions& options,
               std::map<FrameId, NodeBlock>* blocks, BundleResult* result) {
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  std::unique_ptr<ceres::LossFunction> loss(MakeLoss(options));
  std::unique_ptr<ceres::Manifold> angle(AngleManifoldFunctor::Create());
  std::set<FrameId> used;
  // Per node: count, sum and sum of squares of its correspondence points (scale stiffness).
  struct Spread {
    double n = 0;
    Eigen::Vector2d sum = Eigen::Vector2d::Zero();
    double sum2 = 0;
    void Add(const Eigen::Vector2d& p) {
      n += 1;
      sum += p;
      sum2 += p.squaredNorm();
    }
    double Stiffness() const { return n > 0 ? sum2 - sum.squaredNorm() / n : 0.0; }
  };
  std::map<FrameId, Spread> spread;
  size_t residuals = 0;
  for (size_t k = 0; k < setup.pairs.size(); ++k) {
    if (!keep[k]) continue;
    const FramePair& p = *setup.pairs[k];
    NodeBlock& a = blocks->at(p.i);
    NodeBlock& b = blocks->at(p.j);
    for (const Correspondence& c : p.correspondences) {
      if (options.estimate_scale) {
        problem.AddResidualBlock(
            ScaledCorrespondenceResidual::Create(c.in_i.cast<double>(), c.in_j.cast<double>()),
            loss.get(), a.t, &a.theta, &a.log_s, b.t, &b.theta, &b.log_s);
      } else {
        problem.AddResidualBlock(CorrespondenceResidual::Create(c.in_i.cast<double>(), c.in_j.cast<double>()),
                                 loss.get(), a.t, &a.theta, b.t, &b.theta);
      }
      spread[p.i].Add(c.in_i.cast<double>());
      spread[p.j].Add(c.in_j.cast<double>());
      ++residuals;
    }
    used.insert(p.i);
    used.insert(p.j);
  }
  for (FrameId id : used) {
    NodeBlock& b = blocks->at(id);
    problem.SetManifold(&b.theta, angle.get());
    if (options.estimate_scale)
      problem.AddResidualBlock(ScalePrior::Create(std::sqrt(options.scale_prior * std::max(1.0, spread[id].Stiffness()))),
                               nullptr, &b.log_s);
    if (constant.count(id)) {
      problem.SetParameterBlockConstant(b.t);
      problem.SetParameterBlockConstant(&b.theta);
      if (options.estimate_scale) problem.SetParameterBlockConstant(&b.log_s);
    }
  }
  result->residuals = residuals;
  if (residuals == 0) return;
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                          : ceres::EIGEN_SPARSE;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.num_threads = ResolveThreads(options.threads);
  solver.minimizer_progress_to_stdout = false;
  solver.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  result->iterations += static_cast<int>(summary.iterations.size());
  if (result->initial_cost == 0.0) result->initial_cost = summary.initial_cost;
  result->final_cost = summary.final_cost;
  result->converged = summary.termination_type == ceres::CONVERGENCE;
  result->report = summary.BriefReport();
  if (summary.termination_type == ceres::FAILURE)
    throw std::runtime_error("Ceres solve failed: " + summary.message);
}

}  // namespace

BundleResult SolveBundle(const BundleSetup& setup, const BundleOptions& options) {
  if (!options.Check()) throw UsageError("optimize: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  BundleResult result;
  std::map<FrameId, NodeBlock> blocks;
  for (const auto& [id, pose] : setup.initial) blocks[id] = {{pose.t.x(), pose.t.y()}, pose.theta, 0.0};
  const size_t np = setup.pairs.size();
  std::vector<bool> keep(np, false);
  for (size_t k = 0; k < np; ++k) {
    const FramePair* p = setup.pairs[k];
    keep[k] = p->i != p->j && blocks.count(p->i) && blocks.count(p->j) && !p->correspondences.empty();
  }
  std::vector<bool> ignored(np);
  for (size_t k = 0; k < np; ++k) ignored[k] = !keep[k];
  result.rejected.assign(np, false);
  auto pose_of = [&](FrameId id) {
    const NodeBlock& b = blocks.at(id);
    return Sim2(std::exp(b.log_s), b.theta, Eigen::Vector2d(b.t[0], b.t[1]));
  };

  std::vector<FrameId> nodes;
  for (const auto& kv : setup.initial) nodes.push_back(kv.first);
  MatchGraph graph;
  for (int round = 0;; ++round) {
    // Gauge: per connected part of the kept pairs, keep the given constants or fix the first node.
    std::vector<const FramePair*> kept;
    for (size_t k = 0; k < np; ++k)
      if (keep[k]) kept.push_back(setup.pairs[k]);
    graph = MatchGraph::Build(nodes, kept);
    std::vector<bool> part_fixed(graph.num_components, false);
    result.constant.clear();
    for (FrameId id : setup.constant) {
      const int c = graph.component[graph.node_of.at(id)];
      if (c >= 0) part_fixed[c] = true;
      result.constant.insert(id);
    }
    for (size_t k = 0; k < nodes.size(); ++k) {
      const int c = graph.component[k];
      if (c >= 0 && !part_fixed[c]) {
        part_fixed[c] = true;
        result.constant.insert(nodes[k]);
      }
    }
    SolveOnce(setup, keep, result.constant, options, &blocks, &result);
    // Per-pair residuals; reject the worst offenders (a wrong transform is worse than its
    // neighbours, which it only drags), then solve again.
    double worst = 0;
    std::vector<double> rms(np, -1.0);
    for (size_t k = 0; k < np; ++k) {
      if (!keep[k]) continue;
      const FramePair& p = *setup.pairs[k];
      rms[k] = PairRms(p, pose_of(p.i), pose_of(p.j));
      worst = std::max(worst, rms[k]);
    }
    result.pair_rms = rms;
    if (round >= options.rejection_rounds || worst <= options.max_pair_rms) break;
    const double cut = std::max(options.max_pair_rms, 0.5 * worst);
    for (size_t k = 0; k < np; ++k) {
      if (keep[k] && rms[k] > cut) {
        keep[k] = false;
        result.rejected[k] = true;
        ++result.num_rejected;
      }
    }
  }
  // Scale gauge: the constant node of each part has scale 1 during the solve; afterwards each part
  // is scaled about that node so that its scales have geometric mean 1 (the nominal height).
  if (options.estimate_scale) {
    std::map<int, std::pair<double, int>> log_sum;  // part -> (sum log s, count)
    for (size_t k = 0; k < nodes.size(); ++k) {
      const int c = graph.component[k];
      if (c < 0) continue;
      log_sum[c].first += blocks.at(nodes[k]).log_s;
      ++log_sum[c].second;
    }
    std::map<int, Eigen::Vector2d> origin;
    for (FrameId id : result.constant) {
      const int c = graph.component[graph.node_of.at(id)];
      if (c >= 0 && !origin.count(c)) origin[c] = Eigen::Vector2d(blocks.at(id).t[0], blocks.at(id).t[1]);
    }
    for (size_t k = 0; k < nodes.size(); ++k) {
      const int c = graph.component[k];
      if (c < 0 || !origin.count(c)) continue;
      const double mean = log_sum[c].first / log_sum[c].second, m = std::exp(mean);
      NodeBlock& b = blocks.at(nodes[k]);
      b.log_s -= mean;
      for (int d = 0; d < 2; ++d) b.t[d] = (b.t[d] - origin[c][d]) / m + origin[c][d];
    }
  }
  // Outputs: poses of connected nodes, per-node RMS, parts.
  std::map<FrameId, double> sum2;
  std::map<FrameId, size_t> count;
  for (size_t k = 0; k < np; ++k) {
    if (!keep[k]) continue;
    const FramePair& p = *setup.pairs[k];
    const Sim2 a = pose_of(p.i), b = pose_of(p.j);
    for (const Correspondence& c : p.correspondences) {
      const double e2 = (a * c.in_i.cast<double>() - b * c.in_j.cast<double>()).squaredNorm();
      sum2[p.i] += e2;
      sum2[p.j] += e2;
      ++count[p.i];
      ++count[p.j];
    }
  }
  // Parts renumbered by first node so they are stable across runs.
  std::map<int, int> renumber;
  for (size_t k = 0; k < nodes.size(); ++k) {
    const int c = graph.component[k];
    if (c < 0) continue;
    if (!renumber.count(c)) {
      const int id = static_cast<int>(renumber.size());
      renumber[c] = id;
    }
    const Sim2 s = pose_of(nodes[k]);
    result.poses[nodes[k]] = s.ToRigid();
    result.scales[nodes[k]] = s.scale;
    result.part[nodes[k]] = renumber[c];
    result.node_rms[nodes[k]] = count[nodes[k]] ? std::sqrt(sum2[nodes[k]] / count[nodes[k]]) : 0.0;
  }
  result.num_parts = static_cast<int>(renumber.size());
  for (size_t k = 0; k < np; ++k)
    if (ignored[k]) result.pair_rms[k] = -1.0;
  result.solve_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace mgps
