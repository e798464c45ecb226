#include "stitching/photometry.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <iostream>

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "core/options.h"
#include "core/parallel.h"
#include "mapping/loop_closure.h"
#include "stitching/mosaic.h"

namespace mgps {
namespace {

// The monomials X^a Y^b, a + b <= degree, of normalised coordinates.
void Monomials(double x, double y, int degree, double* out) {
  int k = 0;
  for (int d = 0; d <= degree; ++d)
    for (int a = d; a >= 0; --a) out[k++] = std::pow(x, a) * std::pow(y, d - a);
}

int MonomialCount(int degree) { return (degree + 1) * (degree + 2) / 2; }

// What two overlapping frames share: points, the sums of their values there, and the sums of
// squared differences (raw, and compensated with the gains once known).
struct Shared {
  size_t a = 0, b = 0;
  int points = 0;
  double sum_a = 0, sum_b = 0;
  double sq_raw = 0, sq_after = 0;
};

}  // namespace

bool PhotometryOptions::Check() const {
  if (flat_degree < 0 || flat_degree > 6) return OptionError("mosaic: flat-degree must be in [0, 6]");
  if (grid < 2 || grid > 256) return OptionError("mosaic: gain grid must be in [2, 256]");
  if (!(min_shared > 0 && min_shared <= 1) || !(prior > 0) || threads < 0)
    return OptionError("mosaic: min-shared must be in (0, 1], prior positive, threads >= 0");
  return true;
}

float Photometry::Factor(size_t k, double x, double y) const {
  float f = gain.empty() ? 1.0f : static_cast<float>(gain[k]);
  if (!flat.empty()) {
    const int ix = std::clamp(static_cast<int>(std::lround(x)), 0, flat.cols - 1);
    const int iy = std::clamp(static_cast<int>(std::lround(y)), 0, flat.rows - 1);
    f /= flat.at<float>(iy, ix);
  }
  return f;
}

Photometry EstimatePhotometry(const CameraModel& camera, const std::vector<MosaicFrame>& frames,
                              const PhotometryOptions& options, const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("mosaic: invalid photometry options (see message above)");
  Photometry out;
  const size_t n = frames.size();
  if (n == 0 || (!options.flat_field && !options.gains)) return out;
  const int w = camera.width, h = camera.height;
  const int kMeanLevel = 2, kSampleLevel = 3;
  const double kSampleFactor = std::ldexp(1.0, -kSampleLevel);

  // Each frame read once: its 1/8 image kept for the gains, its 1/4 image (over its mean) summed
  // for the flat field, in chunks of fixed size so that the sum does not depend on the threads.
  std::vector<cv::Mat> small(n);
  cv::Mat sum;
  const size_t chunk = 64;
  std::atomic<size_t> done{0};
  for (size_t first = 0; first < n; first += chunk) {
    const size_t count = std::min(chunk, n - first);
    std::vector<cv::Mat> reduced(count);
    ParallelFor(count, options.threads, [&](size_t q) {
      cv::Mat level = ReadMosaicFrame(frames[first + q].image_path, camera);
      for (int l = 0; l < kSampleLevel; ++l) {
        cv::Mat down;
        cv::pyrDown(level, down);
        level = down;
        if (l + 1 == kMeanLevel) {
          cv::Mat f;
          level.convertTo(f, CV_32F);
          const double mean = cv::mean(f)[0];
          reduced[q] = f / std::max(mean, 1.0);
        }
      }
      small[first + q] = level;
      const size_t d = ++done;
      if (progress) progress(d, n);
    });
    for (const cv::Mat& r : reduced) {
      if (sum.empty()) sum = cv::Mat::zeros(r.size(), CV_32F);
      sum += r;
    }
  }

  // Flat field: a polynomial fitted to the mean of the frames.
  const double hx = 0.5 * w, hy = 0.5 * h;
  if (options.flat_field) {
    const int terms = MonomialCount(options.flat_degree);
    const double f = std::ldexp(1.0, kMeanLevel);
    Eigen::MatrixXd design(sum.rows * sum.cols, terms);
    Eigen::VectorXd value(sum.rows * sum.cols);
    std::vector<double> m(terms);
    for (int v = 0; v < sum.rows; ++v) {
      for (int u = 0; u < sum.cols; ++u) {
        const int row = v * sum.cols + u;
        Monomials(((u + 0.5) * f - 0.5 - camera.cx) / hx, ((v + 0.5) * f - 0.5 - camera.cy) / hy,
                  options.flat_degree, m.data());
        for (int t = 0; t < terms; ++t) design(row, t) = m[t];
        value(row) = sum.at<float>(v, u) / static_cast<double>(n);
      }
    }
    const Eigen::VectorXd coef = design.colPivHouseholderQr().solve(value);
    out.flat = cv::Mat(h, w, CV_32F);
    double total = 0;
    for (int y = 0; y < h; ++y) {
      float* row = out.flat.ptr<float>(y);
      for (int x = 0; x < w; ++x) {
        Monomials((x - camera.cx) / hx, (y - camera.cy) / hy, options.flat_degree, m.data());
        double s = 0;
        for (int t = 0; t < terms; ++t) s += coef(t) * m[t];
        row[x] = static_cast<float>(std::max(s, 0.05));
        total += row[x];
      }
    }
    out.flat /= total / (static_cast<double>(w) * h);
    const double centre = out.flat.at<float>(std::clamp(static_cast<int>(std::lround(camera.cy)), 0, h - 1),
                                             std::clamp(static_cast<int>(std::lround(camera.cx)), 0, w - 1));
    const double corners = 0.25 * (out.flat.at<float>(0, 0) + out.flat.at<float>(0, w - 1) +
                                   out.flat.at<float>(h - 1, 0) + out.flat.at<float>(h - 1, w - 1));
    out.corner_ratio = corners / centre;
  }

  // Overlapping pairs by the poses: footprint centres within a frame diagonal.
  const double diag = std::hypot(w, h);
  const Eigen::Vector2d centre(camera.cx, camera.cy);
  FootprintIndex index(diag);
  for (size_t k = 0; k < n; ++k) index.Insert(static_cast<int>(k), frames[k].map_from_frame * centre);
  std::vector<Shared> shared;
  for (size_t a = 0; a < n; ++a) {
    std::vector<int> near = index.Near(frames[a].map_from_frame * centre, diag);
    std::sort(near.begin(), near.end());
    for (int b : near)
      if (static_cast<size_t>(b) > a) shared.push_back({a, static_cast<size_t>(b)});
  }
  // The grid of ideal points of frame a, and where each lies in frame b.
  const int g = options.grid;
  const double margin = 4.0;
  auto inside = [&](const Eigen::Vector2d& d) {
    return d.x() >= margin && d.y() >= margin && d.x() <= w - 1 - margin && d.y() <= h - 1 - margin;
  };
  auto visit = [&](const Shared& s, const auto& fn) {
    const Sim2 b_from_a = frames[s.b].map_from_frame.Inverse() * frames[s.a].map_from_frame;
    for (int gy = 0; gy < g; ++gy) {
      for (int gx = 0; gx < g; ++gx) {
        const Eigen::Vector2d ideal_a((gx + 0.5) * w / g - 0.5, (gy + 0.5) * h / g - 0.5);
        const Eigen::Vector2d da = camera.Distort(ideal_a);
        const Eigen::Vector2d db = camera.Distort(b_from_a * ideal_a);
        if (!inside(da) || !inside(db)) continue;
        fn(da, db);
      }
    }
  };
  auto flat_at = [&](const Eigen::Vector2d& d) {
    if (out.flat.empty()) return 1.0;
    return static_cast<double>(out.flat.at<float>(std::clamp(static_cast<int>(std::lround(d.y())), 0, h - 1),
                                                  std::clamp(static_cast<int>(std::lround(d.x())), 0, w - 1)));
  };
  ParallelFor(shared.size(), options.threads, [&](size_t k) {
    Shared& s = shared[k];
    visit(s, [&](const Eigen::Vector2d& da, const Eigen::Vector2d& db) {
      const double ra = SampleReduced(small[s.a], kSampleFactor, da.x(), da.y());
      const double rb = SampleReduced(small[s.b], kSampleFactor, db.x(), db.y());
      ++s.points;
      s.sum_a += ra / flat_at(da);
      s.sum_b += rb / flat_at(db);
      s.sq_raw += (ra - rb) * (ra - rb);
    });
  });
  const int need = static_cast<int>(std::ceil(options.min_shared * g * g));
  shared.erase(std::remove_if(shared.begin(), shared.end(),
                              [&](const Shared& s) { return s.points < need || s.sum_a <= 0 || s.sum_b <= 0; }),
               shared.end());
  out.pairs = shared.size();

  std::vector<double> log_gain(n, 0.0);
  if (options.gains && !shared.empty()) {
    std::vector<Eigen::Triplet<double>> t;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(n));
    for (size_t k = 0; k < n; ++k) t.emplace_back(k, k, options.prior);
    for (const Shared& s : shared) {
      const double wgt = s.points;
      const double y = std::log(s.sum_b / s.sum_a);  // log g_a - log g_b
      t.emplace_back(s.a, s.a, wgt);
      t.emplace_back(s.b, s.b, wgt);
      t.emplace_back(s.a, s.b, -wgt);
      t.emplace_back(s.b, s.a, -wgt);
      rhs(s.a) += wgt * y;
      rhs(s.b) -= wgt * y;
    }
    Eigen::SparseMatrix<double> normal(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
    normal.setFromTriplets(t.begin(), t.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(normal);
    if (solver.info() != Eigen::Success) throw std::runtime_error("mosaic: the gain system could not be factored");
    const Eigen::VectorXd x = solver.solve(rhs);
    out.gain.resize(n);
    for (size_t k = 0; k < n; ++k) log_gain[k] = x(static_cast<Eigen::Index>(k)), out.gain[k] = std::exp(log_gain[k]);
  }

  // The overlap residual before and after.
  ParallelFor(shared.size(), options.threads, [&](size_t k) {
    Shared& s = shared[k];
    const double ga = std::exp(log_gain[s.a]), gb = std::exp(log_gain[s.b]);
    visit(s, [&](const Eigen::Vector2d& da, const Eigen::Vector2d& db) {
      const double va = ga * SampleReduced(small[s.a], kSampleFactor, da.x(), da.y()) / flat_at(da);
      const double vb = gb * SampleReduced(small[s.b], kSampleFactor, db.x(), db.y()) / flat_at(db);
      s.sq_after += (va - vb) * (va - vb);
    });
  });
  double sq_raw = 0, sq_after = 0, points = 0;
  for (const Shared& s : shared) sq_raw += s.sq_raw, sq_after += s.sq_after, points += s.points;
  if (points > 0) {
    out.overlap_rms_before = std::sqrt(sq_raw / points);
    out.overlap_rms_after = std::sqrt(sq_after / points);
  }
  return out;
}

}  // namespace mgps
