#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "core/camera.h"
#include "core/rigid2.h"
#include "core/rigid_fit.h"

namespace mgps {
namespace {

void ExpectNear(const Rigid2& a, const Rigid2& b, double tol = 1e-9) {
  EXPECT_NEAR(AngleDistance(a.theta, b.theta), 0.0, tol);
  EXPECT_NEAR((a.t - b.t).norm(), 0.0, tol);
}

// n correspondences src -> dst over a 1000 x 1000 px field, drawn from `seed`: every
// inlier_every-th is `truth` of its source plus 0.3 px noise, the others random points.
template <typename Transform>
void InliersAmongOutliers(const Transform& truth, int n, int inlier_every, uint64_t seed,
                          std::vector<Eigen::Vector2d>* src, std::vector<Eigen::Vector2d>* dst) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1000);
  std::normal_distribution<double> noise(0, 0.3);
  for (int i = 0; i < n; ++i) {
    src->emplace_back(u(rng), u(rng));
    dst->push_back(i % inlier_every == 0 ? truth * src->back() + Eigen::Vector2d(noise(rng), noise(rng))
                                         : Eigen::Vector2d(u(rng), u(rng)));
  }
}

TEST(Rigid2, ComposeWithInverseIsIdentity) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1000, 1000), a(-10, 10);
  for (int i = 0; i < 100; ++i) {
    const Rigid2 t(a(rng), u(rng), u(rng));
    ExpectNear(t * t.Inverse(), Rigid2::Identity());
    ExpectNear(t.Inverse() * t, Rigid2::Identity());
  }
}

TEST(Rigid2, ComposeMatchesPointApplication) {
  const Rigid2 a(0.3, 10, -4), b(-1.2, 3, 7);
  const Eigen::Vector2d p(5, 9);
  EXPECT_NEAR(((a * b) * p - a * (b * p)).norm(), 0.0, 1e-12);
  // Direction names chain: map_from_frame = map_from_region * region_from_frame.
  const Rigid2 map_from_region = a, region_from_frame = b;
  const Rigid2 map_from_frame = map_from_region * region_from_frame;
  EXPECT_NEAR((map_from_frame.Inverse() * (map_from_frame * p) - p).norm(), 0.0, 1e-12);
}

TEST(Rigid2, MatrixRoundTrip) {
  const Rigid2 t(2.5, -30.25, 1e4);
  const Eigen::Matrix3d m = t.ToMatrix();
  ExpectNear(Rigid2::FromMatrix(m), t);
  EXPECT_DOUBLE_EQ(m(2, 2), 1.0);
  EXPECT_DOUBLE_EQ(m(2, 0), 0.0);
  const Eigen::Vector2d p(3, 4);
  EXPECT_NEAR(((m * p.homogeneous()).head<2>() - t * p).norm(), 0.0, 1e-9);
}

TEST(Rigid2, PositiveAngleRotatesXTowardsY) {
  const Rigid2 t(M_PI / 2, 0, 0);
  EXPECT_NEAR((t * Eigen::Vector2d(1, 0) - Eigen::Vector2d(0, 1)).norm(), 0.0, 1e-12);
}

TEST(Rigid2, WrapAngle) {
  EXPECT_NEAR(WrapAngle(3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(WrapAngle(-3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(WrapAngle(2 * M_PI + 0.1), 0.1, 1e-12);
  EXPECT_NEAR(WrapAngle(-0.1), -0.1, 1e-12);
  EXPECT_NEAR(AngleDistance(M_PI - 0.01, -M_PI + 0.01), 0.02, 1e-12);
  for (double a = -20; a < 20; a += 0.37) {
    const double w = WrapAngle(a);
    EXPECT_GT(w, -M_PI);
    EXPECT_LE(w, M_PI);
    EXPECT_NEAR(std::cos(w), std::cos(a), 1e-9);
    EXPECT_NEAR(std::sin(w), std::sin(a), 1e-9);
  }
}

TEST(Sim2, InverseAndCompose) {
  const Sim2 s(1.02, 0.7, Eigen::Vector2d(4, -2));
  const Sim2 id = s * s.Inverse();
  EXPECT_NEAR(id.scale, 1.0, 1e-12);
  EXPECT_NEAR(id.theta, 0.0, 1e-12);
  EXPECT_NEAR(id.t.norm(), 0.0, 1e-12);
  const Eigen::Vector2d p(10, 20);
  EXPECT_NEAR((s.Inverse() * (s * p) - p).norm(), 0.0, 1e-12);
  EXPECT_NEAR(((s.ToMatrix() * p.homogeneous()).head<2>() - s * p).norm(), 0.0, 1e-12);
}

TEST(Camera, UndistortInvertsDistort) {
  CameraModel c = CameraModel::Nominal(1280, 1024, 0.16, 260);
  c.k1 = -0.04;
  c.k2 = 0.01;
  c.p1 = 0.001;
  c.p2 = -0.0005;
  ASSERT_TRUE(c.Check());
  for (double x : {0.0, 100.0, 639.5, 1279.0})
    for (double y : {0.0, 511.5, 1023.0}) {
      const Eigen::Vector2d ideal(x, y);
      EXPECT_NEAR((c.Undistort(c.Distort(ideal)) - ideal).norm(), 0.0, 1e-6);
    }
  // Barrel distortion pulls the corners inwards.
  EXPECT_LT((c.Distort(Eigen::Vector2d(0, 0)) - Eigen::Vector2d(c.cx, c.cy)).norm(),
            Eigen::Vector2d(c.cx, c.cy).norm());
}

TEST(Camera, CheckRejectsBadValues) {
  CameraModel c;
  EXPECT_TRUE(c.Check());
  c.mm_per_px = 0;
  EXPECT_FALSE(c.Check());
  c = CameraModel();
  c.width = -1;
  EXPECT_FALSE(c.Check());
}

TEST(RigidFit, LeastSquaresRecoversExactTransform) {
  const Rigid2 truth(0.4, 12, -5);
  std::vector<Eigen::Vector2d> src, dst;
  for (int i = 0; i < 10; ++i) {
    src.emplace_back(i * 7.0, (i * i) % 13);
    dst.push_back(truth * src.back());
  }
  ExpectNear(FitRigid2(src, dst), truth, 1e-9);
}

TEST(RigidFit, RansacFindsInliersAmongManyOutliers) {
  const Rigid2 truth(-2.1, 300, 40);
  std::vector<Eigen::Vector2d> src, dst;
  InliersAmongOutliers(truth, 300, 5, 3, &src, &dst);  // 20% inliers
  RansacOptions o;
  o.threshold = 3;
  o.seed = 11;
  const RansacResult r = RansacRigid2(src, dst, o);
  ASSERT_TRUE(r.success);
  EXPECT_NEAR(r.model.theta, truth.theta, 1e-3);
  EXPECT_NEAR((r.model.t - truth.t).norm(), 0.0, 0.5);
  EXPECT_GE(r.inliers.size(), 58u);
  EXPECT_LE(r.inliers.size(), 66u);
  EXPECT_LT(r.rms, 1.0);
  // Deterministic for a seed.
  const RansacResult again = RansacRigid2(src, dst, o);
  EXPECT_EQ(again.inliers, r.inliers);
}

TEST(RigidFit, RansacRejectsPureNoise) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0, 1000);
  std::vector<Eigen::Vector2d> src, dst;
  for (int i = 0; i < 200; ++i) {
    src.emplace_back(u(rng), u(rng));
    dst.emplace_back(u(rng), u(rng));
  }
  RansacOptions o;
  o.min_inliers = 10;
  EXPECT_FALSE(RansacRigid2(src, dst, o).success);
}

TEST(SimFit, LeastSquaresRecoversExactSimilarity) {
  const Sim2 truth(1.07, -0.9, Eigen::Vector2d(30, 12));
  std::vector<Eigen::Vector2d> src, dst;
  for (int i = 0; i < 10; ++i) {
    src.emplace_back(i * 9.0, (i * i) % 17);
    dst.push_back(truth * src.back());
  }
  const Sim2 fit = FitSim2(src, dst);
  EXPECT_NEAR(fit.scale, truth.scale, 1e-12);
  EXPECT_NEAR(AngleDistance(fit.theta, truth.theta), 0.0, 1e-12);
  EXPECT_NEAR((fit.t - truth.t).norm(), 0.0, 1e-9);
  // The rigid pose that agrees with it at a point: same image of the point, same rotation.
  const Eigen::Vector2d p(320, 240);
  const Rigid2 rigid = RigidAtPoint(fit, p);
  EXPECT_NEAR((rigid * p - truth * p).norm(), 0.0, 1e-9);
  EXPECT_NEAR(AngleDistance(rigid.theta, truth.theta), 0.0, 1e-12);
}

TEST(SimFit, RansacFindsTheScaleWithinItsBoundsOnly) {
  const Sim2 truth(0.93, 1.2, Eigen::Vector2d(-50, 400));
  std::vector<Eigen::Vector2d> src, dst;
  InliersAmongOutliers(truth, 300, 4, 4, &src, &dst);
  RansacOptions o;
  o.threshold = 3;
  o.seed = 2;
  o.min_scale = 0.9;
  o.max_scale = 1.1;
  const RansacSim2Result r = RansacSim2(src, dst, o);
  ASSERT_TRUE(r.success);
  EXPECT_NEAR(r.model.scale, truth.scale, 1e-3);
  EXPECT_NEAR((r.model.t - truth.t).norm(), 0.0, 1.0);
  EXPECT_GE(r.inliers.size(), 70u);
  EXPECT_EQ(RansacSim2(src, dst, o).inliers, r.inliers);  // deterministic
  // A rigid RANSAC cannot explain a 7 % scale over a 1000 px field at 3 px.
  EXPECT_LT(RansacRigid2(src, dst, o).inliers.size(), r.inliers.size() / 2);
  // Outside the bounds the true model is never proposed.
  o.min_scale = 0.97;
  o.max_scale = 1.03;
  const RansacSim2Result bounded = RansacSim2(src, dst, o);
  EXPECT_LT(bounded.inliers.size(), r.inliers.size() / 2);
  // An acceptance test applies to every inlier: here, only even indices may be inliers.
  o.min_scale = 0.9;
  o.max_scale = 1.1;
  const RansacSim2Result even = RansacSim2(src, dst, o, [](int i, const Sim2&) { return i % 2 == 0; });
  ASSERT_TRUE(even.success);
  for (int i : even.inliers) EXPECT_EQ(i % 2, 0);
}

}  // namespace
}  // namespace mgps
