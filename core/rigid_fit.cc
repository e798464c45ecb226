#include "core/rigid_fit.h"
#include "core/options.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <random>

namespace mgps {

namespace {

// Centroids and the sums of dot and cross products (and src spread) of the centred points: all
// that the least-squares rotation, scale and translation need.
struct PairMoments {
  Eigen::Vector2d src_mean = Eigen::Vector2d::Zero(), dst_mean = Eigen::Vector2d::Zero();
  double dot = 0, cross = 0, src_spread = 0;
};

PairMoments Moments(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst) {
  PairMoments m;
  const size_t n = src.size();
  for (size_t i = 0; i < n; ++i) {
    m.src_mean += src[i];
    m.dst_mean += dst[i];
  }
  m.src_mean /= static_cast<double>(n);
  m.dst_mean /= static_cast<double>(n);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d a = src[i] - m.src_mean, b = dst[i] - m.dst_mean;
    m.dot += a.dot(b);
    m.cross += a.x() * b.y() - a.y() * b.x();
    m.src_spread += a.squaredNorm();
  }
  return m;
}

}  // namespace

Rigid2 FitRigid2(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst) {
  const PairMoments m = Moments(src, dst);
  Rigid2 t(std::atan2(m.cross, m.dot), Eigen::Vector2d::Zero());
  t.t = m.dst_mean - t.R() * m.src_mean;
  return t;
}

Sim2 FitSim2(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst) {
  const PairMoments m = Moments(src, dst);
  Sim2 t(m.src_spread > 0 ? std::hypot(m.dot, m.cross) / m.src_spread : 1.0, std::atan2(m.cross, m.dot),
         Eigen::Vector2d::Zero());
  t.t = m.dst_mean - t * m.src_mean;
  return t;
}

bool RansacOptions::Check() const {
  if (!(threshold > 0)) return OptionError("ransac: threshold must be positive");
  if (max_iterations < 1) return OptionError("ransac: max_iterations must be >= 1");
  if (!(confidence > 0 && confidence < 1)) return OptionError("ransac: confidence must be in (0, 1)");
  if (!(min_scale > 0 && max_scale >= min_scale)) return OptionError("ransac: need 0 < min_scale <= max_scale");
  if (min_inliers < 2) return OptionError("ransac: min_inliers must be >= 2");
  return true;
}

namespace {

std::vector<int> CollectInliers(const std::vector<Eigen::Vector2d>& src,
                                const std::vector<Eigen::Vector2d>& dst, const Rigid2& model,
                                double threshold2) {
  std::vector<int> inliers;
  const Eigen::Matrix2d r = model.R();
  for (size_t i = 0; i < src.size(); ++i) {
    if ((r * src[i] + model.t - dst[i]).squaredNorm() <= threshold2)
      inliers.push_back(static_cast<int>(i));
  }
  return inliers;
}

// Lowers *iterations to what the confidence needs now that `inliers` of n fit; false when a
// sample cannot fail any more.
bool KeepSampling(size_t inliers, int n, double confidence, int it, int* iterations) {
  const double w = static_cast<double>(inliers) / n;
  const double p_fail = 1.0 - w * w;
  if (p_fail <= 0) return false;
  const double needed = std::log(1.0 - confidence) / std::log(p_fail);
  if (needed < *iterations) *iterations = std::max(it + 1, static_cast<int>(std::ceil(needed)));
  return true;
}

// fit (FitRigid2 or FitSim2) on the correspondences idx.
template <class Fit>
auto FitSubset(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst,
               const std::vector<int>& idx, Fit fit) {
  std::vector<Eigen::Vector2d> a, b;
  a.reserve(idx.size());
  b.reserve(idx.size());
  for (int i : idx) {
    a.push_back(src[i]);
    b.push_back(dst[i]);
  }
  return fit(a, b);
}

// The result of RANSAC's final model on its inliers: success with their RMS residual, or no
// success when fewer than min_inliers remain.
template <typename Result, typename Model>
Result Accepted(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst, const Model& model,
                std::vector<int> inliers, int min_inliers) {
  Result result;
  if (static_cast<int>(inliers.size()) < min_inliers) return result;
  double sum2 = 0;
  for (int i : inliers) sum2 += (model * src[i] - dst[i]).squaredNorm();
  result.success = true;
  result.model = model;
  result.rms = std::sqrt(sum2 / inliers.size());
  result.inliers = std::move(inliers);
  return result;
}

}  // namespace

RansacResult RansacRigid2(const std::vector<Eigen::Vector2d>& src,
                          const std::vector<Eigen::Vector2d>& dst, const RansacOptions& options) {
  RansacResult result;
  const int n = static_cast<int>(src.size());
  if (n < 2 || n < options.min_inliers) return result;
  std::mt19937_64 rng(options.seed);
  std::uniform_int_distribution<int> pick(0, n - 1);
  const double threshold2 = options.threshold * options.threshold;
  std::vector<int> best;
  int iterations = options.max_iterations;
  for (int it = 0; it < iterations; ++it) {
    const int i = pick(rng);
    int j = pick(rng);
    if (i == j) continue;
    const Eigen::Vector2d ds = src[j] - src[i], dd = dst[j] - dst[i];
    // Rigid: the two distances must agree; skip degenerate or inconsistent samples early.
    if (ds.squaredNorm() < 1e-6 || std::abs(ds.norm() - dd.norm()) > 2.0 * options.threshold) continue;
    const double theta = std::atan2(dd.y(), dd.x()) - std::atan2(ds.y(), ds.x());
    Rigid2 model(theta, Eigen::Vector2d::Zero());
    model.t = dst[i] - model.R() * src[i];
    std::vector<int> inliers = CollectInliers(src, dst, model, threshold2);
    if (inliers.size() > best.size()) {
      best = std::move(inliers);
      if (!KeepSampling(best.size(), n, options.confidence, it, &iterations)) break;
    }
  }
  if (static_cast<int>(best.size()) < std::max(2, options.min_inliers)) return result;
  Rigid2 model = FitSubset(src, dst, best, FitRigid2);
  std::vector<int> refined = CollectInliers(src, dst, model, threshold2);
  if (refined.size() >= best.size()) {
    best = std::move(refined);
    model = FitSubset(src, dst, best, FitRigid2);
  }
  return Accepted<decltype(result)>(src, dst, model, std::move(best), options.min_inliers);
}

RansacSim2Result RansacSim2(const std::vector<Eigen::Vector2d>& src,
                            const std::vector<Eigen::Vector2d>& dst, const RansacOptions& options,
                            const std::function<bool(int, const Sim2&)>& accept) {
  RansacSim2Result result;
  const int n = static_cast<int>(src.size());
  if (n < 2 || n < options.min_inliers) return result;
  const double threshold2 = options.threshold * options.threshold;
  auto collect = [&](const Sim2& model) {
    std::vector<int> inliers;
    const Eigen::Matrix2d sr = model.scale * Rigid2(model.theta, 0, 0).R();
    for (int i = 0; i < n; ++i)
      if ((sr * src[i] + model.t - dst[i]).squaredNorm() <= threshold2 && (!accept || accept(i, model)))
        inliers.push_back(i);
    return inliers;
  };
  std::mt19937_64 rng(options.seed);
  std::uniform_int_distribution<int> pick(0, n - 1);
  std::vector<int> best;
  int iterations = options.max_iterations;
  for (int it = 0; it < iterations; ++it) {
    const int i = pick(rng);
    const int j = pick(rng);
    if (i == j) continue;
    const Eigen::Vector2d ds = src[j] - src[i], dd = dst[j] - dst[i];
    // Short baselines give a noisy scale: a pair closer than 4 thresholds says little.
    if (ds.squaredNorm() < 16.0 * threshold2) continue;
    const double s = std::sqrt(dd.squaredNorm() / ds.squaredNorm());
    if (s < options.min_scale || s > options.max_scale) continue;
    Sim2 model(s, std::atan2(dd.y(), dd.x()) - std::atan2(ds.y(), ds.x()), Eigen::Vector2d::Zero());
    model.t = dst[i] - model * src[i];
    std::vector<int> inliers = collect(model);
    if (inliers.size() > best.size()) {
      best = std::move(inliers);
      if (!KeepSampling(best.size(), n, options.confidence, it, &iterations)) break;
    }
  }
  if (static_cast<int>(best.size()) < std::max(2, options.min_inliers)) return result;
  Sim2 model = FitSubset(src, dst, best, FitSim2);
  for (int round = 0; round < 2; ++round) {
    std::vector<int> refined = collect(model);
    if (refined.size() < best.size() || refined.size() < 2) break;
    best = std::move(refined);
    model = FitSubset(src, dst, best, FitSim2);
  }
  return Accepted<decltype(result)>(src, dst, model, std::move(best), options.min_inliers);
}

}  // namespace mgps
