// Ceres solve time against the number of frames on synthetic zig-zag pose graphs (no rendering),
// a Google Benchmark program:  build/mgps_solve_bench
#include <iostream>
#include <map>
#include <random>

#include <benchmark/benchmark.h>

#include "stitching/bundle.h"

namespace mgps {
namespace {

// Sweeps of 50 frames 640 px apart along x, 614 px across, turned round on return sweeps;
// sequential pairs and loop pairs to the two nearest frames of the previous sweep, 40
// correspondences each with 0.3 px noise.
void Graph(int frames, std::map<FrameId, Rigid2>* truth, std::vector<FramePair>* pairs) {
  std::mt19937_64 rng(frames);
  std::normal_distribution<double> noise(0, 0.3);
  std::uniform_real_distribution<double> u(0, 1);
  const int per_sweep = 50;
  for (int k = 0; k < frames; ++k) {
    const int s = k / per_sweep, i = k % per_sweep;
    const double x = (s % 2 ? per_sweep - 1 - i : i) * 640.0, y = s * 614.0;
    // Frame centre at (x, y): t = (x, y) - R c.
    const Rigid2 turn(s % 2 ? M_PI : 0.0, 0, 0);
    (*truth)[k] = Rigid2(turn.theta, Eigen::Vector2d(x, y) - turn.R() * Eigen::Vector2d(639.5, 511.5));
  }
  auto add = [&](int a, int b) {
    FramePair p;
    p.i = a;
    p.j = b;
    p.kind = std::abs(a - b) == 1 ? PairKind::kSequential : PairKind::kLoop;
    p.j_from_i = truth->at(b).Inverse() * truth->at(a);
    for (int c = 0; c < 40; ++c) {
      // Points in the overlap: inside both 1280x1024 footprints.
      Eigen::Vector2d m;
      for (int tries = 0; tries < 100; ++tries) {
        const Eigen::Vector2d in_a(1280 * u(rng), 1024 * u(rng));
        const Eigen::Vector2d in_b = p.j_from_i * in_a;
        if (in_b.x() >= 0 && in_b.y() >= 0 && in_b.x() < 1280 && in_b.y() < 1024) {
          p.correspondences.push_back({in_a.cast<float>(), (in_b + Eigen::Vector2d(noise(rng), noise(rng))).cast<float>()});
          break;
        }
      }
    }
    if (p.correspondences.size() >= 10) pairs->push_back(p);
  };
  for (int k = 0; k + 1 < frames; ++k) add(k, k + 1);
  for (int k = per_sweep; k < frames; ++k) {
    const int s = k / per_sweep, i = k % per_sweep;
    const int mirror = (s - 1) * per_sweep + (per_sweep - 1 - i);
    add(mirror, k);
    if (i > 0) add(mirror + 1, k);
  }
}

void BM_SolveBundle(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  std::map<FrameId, Rigid2> truth;
  std::vector<FramePair> pairs;
  Graph(n, &truth, &pairs);
  BundleSetup setup;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> d(0, 1);
  for (const auto& [id, pose] : truth)
    setup.initial[id] = Rigid2(pose.theta + 0.002 * d(rng), pose.t + Eigen::Vector2d(3 * d(rng), 3 * d(rng)));
  for (const FramePair& p : pairs) setup.pairs.push_back(&p);
  BundleOptions options;
  options.threads = 2;
  for (auto _ : state) {
    const BundleResult r = SolveBundle(setup, options);
    if (r.num_parts != 1) state.SkipWithError("the graph fell apart");
    state.counters["residuals"] = static_cast<double>(r.residuals);
    state.counters["iterations"] = r.iterations;
    state.counters["solve_s"] = r.solve_seconds;
  }
  state.counters["pairs"] = static_cast<double>(pairs.size());
}
BENCHMARK(BM_SolveBundle)->Arg(500)->Arg(1000)->Arg(2000)->Arg(5000)->Iterations(1)->Unit(benchmark::kSecond);

}  // namespace
}  // namespace mgps

BENCHMARK_MAIN();
