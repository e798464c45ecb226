// The Ceres pieces of the map optimization (paper section "Image Stitching"; docs/design.md section 5):
// one residual per inlier correspondence and an angle manifold, after Ceres'
// examples/slam/pose_graph_2d.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/autodiff_manifold.h>
#include <ceres/manifold.h>

#include <Eigen/Core>

namespace mgps {

// Wraps an angle to [-pi, pi) for double and Jet alike.
template <typename T>
T WrapAngleT(const T& a) {
  using std::floor;
  const T two_pi(2.0 * M_PI);
  return a - two_pi * floor((a + T(M_PI)) / two_pi);
}

// The angle of a pose lives on the circle: x [+] delta = wrap(x + delta).
struct AngleManifoldFunctor {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    *x_plus_delta = WrapAngleT(*x + *delta);
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    *y_minus_x = WrapAngleT(*y - *x);
    return true;
  }
  static ceres::Manifold* Create() {
    return new ceres::AutoDiffManifold<AngleManifoldFunctor, 1, 1>;
  }
};

// Two observations of one ground point, p in frame i and q in frame j (ideal pixels), must land
// on the same map pixel:
//   r = (R(theta_i) p + t_i) - (R(theta_j) q + t_j)      [map pixels, 2 residuals]
// Parameter blocks: t_i[2], theta_i[1], t_j[2], theta_j[1] (map_from_frame of i and j).
// The same residual links regions when p, q are given in region coordinates.
class CorrespondenceResidual {
 public:
  CorrespondenceResidual(const Eigen::Vector2d& p, const Eigen::Vector2d& q) : p_(p), q_(q) {}

  template <typename T>
  bool operator()(const T* t_i, const T* theta_i, const T* t_j, const T* theta_j, T* r) const {
    using std::cos;
    using std::sin;
    const T ci = cos(*theta_i), si = sin(*theta_i);
    const T cj = cos(*theta_j), sj = sin(*theta_j);
    const T xi = ci * T(p_.x()) - si * T(p_.y()) + t_i[0];
    const T yi = si * T(p_.x()) + ci * T(p_.y()) + t_i[1];
    const T xj = cj * T(q_.x()) - sj * T(q_.y()) + t_j[0];
    const T yj = sj * T(q_.x()) + cj * T(q_.y()) + t_j[1];
    r[0] = xi - xj;
    r[1] = yi - yj;
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    return new ceres::AutoDiffCostFunction<CorrespondenceResidual, 2, 2, 1, 2, 1>(
        new CorrespondenceResidual(p, q));
  }

 private:
  Eigen::Vector2d p_;
  Eigen::Vector2d q_;
};

// The same with a relative scale per frame (camera-height change), exp(log_s) p:
//   r = (s_i R(theta_i) p + t_i) - (s_j R(theta_j) q + t_j),  s = exp(log_s)
// Parameter blocks: t_i[2], theta_i[1], log_s_i[1], t_j[2], theta_j[1], log_s_j[1].
class ScaledCorrespondenceResidual {
 public:
  ScaledCorrespondenceResidual(const Eigen::Vector2d& p, const Eigen::Vector2d& q) : p_(p), q_(q) {}

  template <typename T>
  bool operator()(const T* t_i, const T* theta_i, const T* log_s_i, const T* t_j, const T* theta_j,
                  const T* log_s_j, T* r) const {
    using std::cos;
    using std::exp;
    using std::sin;
    const T si = exp(*log_s_i), sj = exp(*log_s_j);
    const T ci = cos(*theta_i) * si, ni = sin(*theta_i) * si;
    const T cj = cos(*theta_j) * sj, nj = sin(*theta_j) * sj;
    r[0] = (ci * T(p_.x()) - ni * T(p_.y()) + t_i[0]) - (cj * T(q_.x()) - nj * T(q_.y()) + t_j[0]);
    r[1] = (ni * T(p_.x()) + ci * T(p_.y()) + t_i[1]) - (nj * T(q_.x()) + cj * T(q_.y()) + t_j[1]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    return new ceres::AutoDiffCostFunction<ScaledCorrespondenceResidual, 2, 2, 1, 1, 2, 1, 1>(
        new ScaledCorrespondenceResidual(p, q));
  }

 private:
  Eigen::Vector2d p_;
  Eigen::Vector2d q_;
};

// Keeps a frame's scale near nominal, which fixes the map's overall scale (otherwise free):
//   r = weight * log_s
class ScalePrior {
 public:
  explicit ScalePrior(double weight) : weight_(weight) {}
  template <typename T>
  bool operator()(const T* log_s, T* r) const {
    r[0] = T(weight_) * log_s[0];
    return true;
  }
  static ceres::CostFunction* Create(double weight) {
    return new ceres::AutoDiffCostFunction<ScalePrior, 1, 1>(new ScalePrior(weight));
  }

 private:
  double weight_;
};

}  // namespace mgps
