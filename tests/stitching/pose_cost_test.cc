// The correspondence residual against numeric derivatives, the angle manifold, and small pose
// graphs with known answers (including a wrong pair that must be rejected, not absorbed).
#include <cmath>
#include <random>

#include <ceres/ceres.h>
#include <ceres/numeric_diff_cost_function.h>
#include <gtest/gtest.h>

#include "stitching/ate.h"
#include "stitching/bundle.h"
#include "stitching/pose_cost.h"

namespace mgps {
namespace {

TEST(CorrespondenceResidual, MatchesNumericDerivatives) {
  const Eigen::Vector2d p(123.4, -56.7), q(-20.5, 300.25);
  std::unique_ptr<ceres::CostFunction> analytic(CorrespondenceResidual::Create(p, q));
  std::unique_ptr<ceres::CostFunction> numeric(
      new ceres::NumericDiffCostFunction<CorrespondenceResidual, ceres::CENTRAL, 2, 2, 1, 2, 1>(
          new CorrespondenceResidual(p, q)));
  double t_i[2] = {10.0, -4.0}, th_i = 0.3, t_j[2] = {-7.0, 2.5}, th_j = 2.9;
  const double* params[4] = {t_i, &th_i, t_j, &th_j};
  double r_a[2], r_n[2], ja[4][4], jn[4][4];
  double* jac_a[4] = {ja[0], ja[1], ja[2], ja[3]};
  double* jac_n[4] = {jn[0], jn[1], jn[2], jn[3]};
  ASSERT_TRUE(analytic->Evaluate(params, r_a, jac_a));
  ASSERT_TRUE(numeric->Evaluate(params, r_n, jac_n));
  const int sizes[4] = {2, 1, 2, 1};
  for (int b = 0; b < 4; ++b)
    for (int k = 0; k < 2 * sizes[b]; ++k) EXPECT_NEAR(ja[b][k], jn[b][k], 1e-6) << "block " << b;
  // The residual formula itself: R(th_i) p + t_i - (R(th_j) q + t_j).
  const Eigen::Vector2d expect = Rigid2(th_i, t_i[0], t_i[1]) * p - Rigid2(th_j, t_j[0], t_j[1]) * q;
  EXPECT_NEAR(r_a[0], expect.x(), 1e-9);
  EXPECT_NEAR(r_a[1], expect.y(), 1e-9);
}

TEST(ScaledCorrespondenceResidual, MatchesNumericDerivatives) {
  const Eigen::Vector2d p(-80.0, 33.3), q(250.0, 12.0);
  std::unique_ptr<ceres::CostFunction> analytic(ScaledCorrespondenceResidual::Create(p, q));
  std::unique_ptr<ceres::CostFunction> numeric(
      new ceres::NumericDiffCostFunction<ScaledCorrespondenceResidual, ceres::CENTRAL, 2, 2, 1, 1, 2, 1, 1>(
          new ScaledCorrespondenceResidual(p, q)));
  double t_i[2] = {1.0, 2.0}, th_i = -1.2, ls_i = 0.004, t_j[2] = {30.0, -2.5}, th_j = 3.0, ls_j = -0.003;
  const double* params[6] = {t_i, &th_i, &ls_i, t_j, &th_j, &ls_j};
  double r_a[2], r_n[2], ja[6][4], jn[6][4];
  double* jac_a[6] = {ja[0], ja[1], ja[2], ja[3], ja[4], ja[5]};
  double* jac_n[6] = {jn[0], jn[1], jn[2], jn[3], jn[4], jn[5]};
  ASSERT_TRUE(analytic->Evaluate(params, r_a, jac_a));
  ASSERT_TRUE(numeric->Evaluate(params, r_n, jac_n));
  const int sizes[6] = {2, 1, 1, 2, 1, 1};
  for (int b = 0; b < 6; ++b)
    for (int k = 0; k < 2 * sizes[b]; ++k) EXPECT_NEAR(ja[b][k], jn[b][k], 1e-5) << "block " << b;
  const Eigen::Vector2d expect = Sim2(std::exp(ls_i), th_i, Eigen::Vector2d(t_i[0], t_i[1])) * p -
                                 Sim2(std::exp(ls_j), th_j, Eigen::Vector2d(t_j[0], t_j[1])) * q;
  EXPECT_NEAR(r_a[0], expect.x(), 1e-9);
  EXPECT_NEAR(r_a[1], expect.y(), 1e-9);
}

TEST(AngleManifold, WrapsAndInverts) {
  std::unique_ptr<ceres::Manifold> m(AngleManifoldFunctor::Create());
  const double x = 3.1, delta = 0.2;
  double y = 0, back = 0;
  ASSERT_TRUE(m->Plus(&x, &delta, &y));
  EXPECT_NEAR(y, 3.3 - 2 * M_PI, 1e-12);
  ASSERT_TRUE(m->Minus(&y, &x, &back));
  EXPECT_NEAR(back, delta, 1e-12);
  double jac = 0;
  ASSERT_TRUE(m->PlusJacobian(&x, &jac));
  EXPECT_NEAR(jac, 1.0, 1e-12);
}

// Frames on a 3x3 grid, each pair of neighbours sharing exact correspondences.
struct GridGraph {
  std::map<FrameId, Rigid2> truth;
  std::vector<FramePair> pairs;
};

GridGraph MakeGrid(uint64_t seed, double noise_px) {
  GridGraph g;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::uniform_real_distribution<double> u(0, 400);
  for (int k = 0; k < 9; ++k)
    g.truth[k] = Rigid2((k % 2) * M_PI + 0.01 * k, (k % 3) * 250.0, (k / 3) * 250.0);
  for (int a = 0; a < 9; ++a) {
    for (int b = a + 1; b < 9; ++b) {
      if ((g.truth[a].t - g.truth[b].t).norm() > 360) continue;
      FramePair p;
      p.i = a;
      p.j = b;
      p.j_from_i = g.truth[b].Inverse() * g.truth[a];
      for (int c = 0; c < 30; ++c) {
        const Eigen::Vector2d in_i(u(rng), u(rng));
        const Eigen::Vector2d in_j = p.j_from_i * in_i + Eigen::Vector2d(noise(rng), noise(rng));
        p.correspondences.push_back({in_i.cast<float>(), in_j.cast<float>()});
      }
      g.pairs.push_back(p);
    }
  }
  return g;
}

TEST(SolveBundle, RecoversKnownPoses) {
  const GridGraph g = MakeGrid(3, 0.0);
  BundleSetup setup;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  for (const auto& [id, pose] : g.truth)
    setup.initial[id] = id == 0 ? pose : Rigid2(pose.theta + 0.02 * n(rng), pose.t + Eigen::Vector2d(5 * n(rng), 5 * n(rng)));
  setup.constant = {0};
  for (const FramePair& p : g.pairs) setup.pairs.push_back(&p);
  BundleOptions options;
  options.threads = 1;
  const BundleResult r = SolveBundle(setup, options);
  ASSERT_EQ(r.poses.size(), 9u);
  for (const auto& [id, pose] : g.truth) {
    EXPECT_NEAR((r.poses.at(id).t - pose.t).norm(), 0.0, 1e-3) << "frame " << id;
    EXPECT_NEAR(AngleDistance(r.poses.at(id).theta, pose.theta), 0.0, 1e-6) << "frame " << id;
  }
  EXPECT_EQ(r.num_rejected, 0);
  EXPECT_EQ(r.num_parts, 1);
}

TEST(SolveBundle, RejectsAWrongPairInsteadOfAbsorbingIt) {
  GridGraph g = MakeGrid(4, 0.3);
  // Corrupt one pair: correspondences consistent with a transform 40 px and 3 degrees off.
  FramePair& bad = g.pairs[3];
  const Rigid2 wrong = Rigid2(0.05, 40.0, -25.0) * bad.j_from_i;
  for (Correspondence& c : bad.correspondences) c.in_j = (wrong * c.in_i.cast<double>()).cast<float>();
  BundleSetup setup;
  for (const auto& [id, pose] : g.truth) setup.initial[id] = pose;
  for (const FramePair& p : g.pairs) setup.pairs.push_back(&p);
  BundleOptions options;
  options.threads = 1;
  const BundleResult r = SolveBundle(setup, options);
  EXPECT_TRUE(r.rejected[3]);
  EXPECT_EQ(r.num_rejected, 1);
  std::vector<Sim2> est;
  std::vector<Sim2> tru;
  for (const auto& [id, pose] : g.truth) {
    est.emplace_back(r.scales.at(id), r.poses.at(id).theta, r.poses.at(id).t);
    tru.emplace_back(pose);
  }
  EXPECT_LT(ComputeAte(est, tru, Eigen::Vector2d(200, 200)).rmse_px, 0.2);
}

TEST(SolveBundle, FixesTheGaugeOfEveryPart) {
  GridGraph g = MakeGrid(6, 0.0);
  // Keep only pairs among frames 0-2 and among 6-8: two parts, none given a constant frame.
  std::vector<const FramePair*> kept;
  for (const FramePair& p : g.pairs)
    if ((p.i < 3 && p.j < 3) || (p.i >= 6 && p.j >= 6)) kept.push_back(&p);
  BundleSetup setup;
  for (const auto& [id, pose] : g.truth) setup.initial[id] = pose;
  setup.pairs = kept;
  BundleOptions options;
  options.threads = 1;
  const BundleResult r = SolveBundle(setup, options);
  EXPECT_EQ(r.num_parts, 2);
  EXPECT_EQ(r.constant.size(), 2u);
  EXPECT_EQ(r.poses.size(), 6u);  // 3, 4, 5 have no pair
  EXPECT_NE(r.part.at(0), r.part.at(8));
}

TEST(ComputeAte, IsInvariantToARigidMotionOfTheEstimate) {
  std::vector<Sim2> truth;
  std::vector<Sim2> est;
  const Rigid2 motion(1.0, 300.0, -40.0);
  for (int k = 0; k < 10; ++k) {
    const Rigid2 t(0.1 * k, 100.0 * k, 7.0 * k * k);
    truth.emplace_back(t);
    est.emplace_back(motion * t);
  }
  AteResult r = ComputeAte(est, truth, Eigen::Vector2d(10, 20));
  EXPECT_NEAR(r.rmse_px, 0.0, 1e-9);
  EXPECT_NEAR(r.rotation_rmse_deg, 0.0, 1e-9);
  est[4].t.x() += 3.0;
  r = ComputeAte(est, truth, Eigen::Vector2d(10, 20));
  EXPECT_GT(r.max_px, 2.0);
  EXPECT_LT(r.max_px, 3.0);
}

}  // namespace
}  // namespace mgps
