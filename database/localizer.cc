#include "database/localizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <mutex>
#include <unordered_map>

#include <flann/flann.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "core/rigid_fit.h"

namespace mgps {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// log10 P(X >= k) for X ~ Poisson(lambda), summed in log space (k small, lambda tiny or not).
double Log10PoissonTail(double lambda, int k) {
  if (k <= 0) return 0.0;
  if (lambda <= 0) return -300.0;
  // P(X >= k) = 1 - sum_{i<k} p_i; for the regime of interest (lambda << k) sum the tail terms.
  double log_p = -lambda + k * std::log(lambda) - std::lgamma(k + 1.0);
  double sum = 0, term = 1;
  for (int i = k; i < k + 200; ++i) {
    sum += term;
    term *= lambda / (i + 1);
    if (term < 1e-16 * sum) break;
  }
  return std::min(0.0, (log_p + std::log(sum)) / std::log(10.0));
}

int64_t CellKey(int64_t i, int64_t j) {
  return static_cast<int64_t>((static_cast<uint64_t>(j) << 32) | (static_cast<uint64_t>(i) & 0xffffffffull));
}

}  // namespace

bool LocateOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "locate: " << what << "\n";
    return false;
  };
  if (flann_trees < 1) return fail("flann_trees must be >= 1");
  if (flann_checks < 1) return fail("flann_checks must be >= 1");
  if (!(scale_margin >= 0 && scale_margin < 1)) return fail("scale_margin must be in [0, 1)");
  if (!(cell_px > 0)) return fail("cell_px must be positive");
  if (candidate_peaks < 1) return fail("candidate_peaks must be >= 1");
  if (peak_neighbourhood < 0 || peak_neighbourhood > 5) return fail("peak_neighbourhood must be in [0, 5]");
  if (!(ransac_threshold_px > 0)) return fail("ransac_threshold_px must be positive");
  if (ransac_iterations < 1) return fail("ransac_iterations must be >= 1");
  if (!(max_angle_error_deg > 0)) return fail("max_angle_error_deg must be positive");
  if (min_inliers < 3) return fail("min_inliers must be >= 3");
  if (!(max_rms_px > 0)) return fail("max_rms_px must be positive");
  if (!(min_distinctness >= 1)) return fail("min_distinctness must be >= 1");
  return sift.Check();
}

struct Localizer::Index {
  int begin = 0;
  int size = 0;
  std::unique_ptr<flann::Index<flann::L2<float>>> index;
};

Localizer::Localizer(const MapDatabase& db, const LocateOptions& options) : db_(db), options_(options) {
  if (!options_.Check()) throw UsageError("locate: invalid options (see message above)");
  const auto t0 = Clock::now();
  CV_Assert(db.descriptors.isContinuous() && db.descriptors.type() == CV_32F);
  // FLANN's randomized trees draw from std::rand: seed it per group for reproducible indices.
  static std::mutex rand_mutex;
  std::lock_guard<std::mutex> lock(rand_mutex);
  for (int g = 0; g < db.num_groups(); ++g) {
    auto idx = std::make_unique<Index>();
    idx->begin = static_cast<int>(db.group_begin[g]);
    idx->size = static_cast<int>(db.group_begin[g + 1] - db.group_begin[g]);
    if (idx->size > 0) {
      flann::Matrix<float> data(const_cast<float*>(db.descriptors.ptr<float>(idx->begin)), idx->size, db.dims);
      std::srand(static_cast<unsigned>(db.seed + 7919u * g));
      idx->index = std::make_unique<flann::Index<flann::L2<float>>>(data, flann::KDTreeIndexParams(options_.flann_trees));
      idx->index->buildIndex();
    }
    groups_.push_back(std::move(idx));
  }
  const double area_m2 = db.CoveredAreaM2();
  double x0, y0, x1, y1;
  db.Bounds(&x0, &y0, &x1, &y1);
  map_area_px2_ = area_m2 > 0 ? area_m2 * 1e6 / (db.mm_per_px * db.mm_per_px)
                              : std::max(1.0, (x1 - x0) * (y1 - y0));
  index_seconds_ = Since(t0);
}

Localizer::~Localizer() = default;

LocateResult Localizer::LocateImage(const std::string& path, const CameraModel* camera, VoteMap* votes) const {
  const auto t0 = Clock::now();
  const cv::Mat image = ReadGrayImage(path);
  FeatureSet f = ExtractSift(image, options_.sift);
  if (camera && camera->HasDistortion()) {
    for (Keypoint& k : f.keypoints) {
      const Eigen::Vector2d p = camera->Undistort(Eigen::Vector2d(k.x, k.y));
      k.x = static_cast<float>(p.x());
      k.y = static_cast<float>(p.y());
    }
  }
  const double t_features = Since(t0);
  LocateResult r = Locate(f, votes);
  r.timings.features = t_features;
  r.timings.total += t_features;
  return r;
}

LocateResult Localizer::Locate(const FeatureSet& query, VoteMap* votes) const {
  LocateResult result;
  const auto t_start = Clock::now();
  result.features = static_cast<int>(query.size());
  if (query.size() < 2 || db_.features.empty()) {
    result.reason = query.size() < 2 ? "too few features in the query" : "empty database";
    result.timings.total = Since(t_start);
    return result;
  }
  if (query.dim() != db_.basis.input_dim())
    throw UsageError("locate: query descriptors have " + std::to_string(query.dim()) +
                     " dimensions, the database basis expects " + std::to_string(db_.basis.input_dim()));

  // 1. Projection.
  auto t0 = Clock::now();
  cv::Mat projected = db_.basis.Project(query.descriptors, db_.dims);
  result.timings.projection = Since(t0);

  // 2. 1-NN in the scale group of each feature (and the neighbour group near a cut).
  t0 = Clock::now();
  const int n = static_cast<int>(query.size());
  std::vector<int> match(n, -1);
  std::vector<float> match_dist(n, std::numeric_limits<float>::max());
  {
    flann::SearchParams params(options_.flann_checks);
    params.cores = 1;
    std::vector<std::vector<int>> by_group(groups_.size());
    for (int i = 0; i < n; ++i) {
      const float s = query.keypoints[i].scale;
      const int g = db_.GroupOfScale(s);
      by_group[g].push_back(i);
      if (options_.scale_margin > 0) {
        if (g > 0 && s <= db_.group_cuts[g - 1] * (1 + options_.scale_margin)) by_group[g - 1].push_back(i);
        if (g + 1 < db_.num_groups() && s >= db_.group_cuts[g] * (1 - options_.scale_margin))
          by_group[g + 1].push_back(i);
      }
    }
    for (size_t g = 0; g < groups_.size(); ++g) {
      const Index& idx = *groups_[g];
      if (!idx.index || by_group[g].empty()) continue;
      const size_t m = by_group[g].size();
      std::vector<float> q(m * db_.dims);
      for (size_t j = 0; j < m; ++j)
        std::copy_n(projected.ptr<float>(by_group[g][j]), db_.dims, &q[j * db_.dims]);
      std::vector<int> ind(m);
      std::vector<float> dist(m);
      flann::Matrix<float> qm(q.data(), m, db_.dims);
      flann::Matrix<int> im(ind.data(), m, 1);
      flann::Matrix<float> dm(dist.data(), m, 1);
      idx.index->knnSearch(qm, im, dm, 1, params);
      for (size_t j = 0; j < m; ++j) {
        const int i = by_group[g][j];
        if (ind[j] >= 0 && dist[j] < match_dist[i]) {
          match[i] = idx.begin + ind[j];
          match_dist[i] = dist[j];
        }
      }
    }
  }
  result.timings.search = Since(t0);

  // 3. Precise voting: each match votes for the query origin in the map.
  t0 = Clock::now();
  struct Vote {
    int query;
    int db;
    int64_t i, j;
  };
  std::vector<Vote> vote_list;
  vote_list.reserve(n);
  std::unordered_map<int64_t, int> counts;
  counts.reserve(2 * n);
  for (int i = 0; i < n; ++i) {
    if (match[i] < 0) continue;
    const Keypoint& k = query.keypoints[i];
    const DatabaseFeature& d = db_.features[match[i]];
    const Rigid2 map_from_feature_db(d.angle, d.x, d.y);
    const Rigid2 frame_from_feature_q(k.angle, k.x, k.y);
    const Rigid2 map_from_frame = map_from_feature_db * frame_from_feature_q.Inverse();
    const int64_t ci = static_cast<int64_t>(std::floor(map_from_frame.t.x() / options_.cell_px));
    const int64_t cj = static_cast<int64_t>(std::floor(map_from_frame.t.y() / options_.cell_px));
    vote_list.push_back({i, match[i], ci, cj});
    ++counts[CellKey(ci, cj)];
    if (votes) votes->origins.emplace_back(map_from_frame.t.cast<float>());
  }
  result.matches = static_cast<int>(vote_list.size());
  // Peaks: cells by decreasing count (ties by key for determinism), distinct ones only.
  std::vector<std::pair<int, int64_t>> cells;
  cells.reserve(counts.size());
  for (const auto& c : counts) cells.emplace_back(c.second, c.first);
  std::sort(cells.begin(), cells.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });
  struct Peak {
    int64_t i, j;
    int votes;
  };
  std::vector<Peak> peaks;
  const int nb = options_.peak_neighbourhood;
  int second_peak = 0;
  for (const auto& c : cells) {
    const int64_t cj = c.second >> 32;
    const int64_t ci = static_cast<int32_t>(c.second & 0xffffffffll);
    bool near = false;
    for (const Peak& p : peaks) near |= std::abs(p.i - ci) <= 2 * nb && std::abs(p.j - cj) <= 2 * nb;
    if (near) continue;
    if (!peaks.empty() && second_peak == 0) second_peak = c.first;
    if (static_cast<int>(peaks.size()) < options_.candidate_peaks) peaks.push_back({ci, cj, c.first});
    if (static_cast<int>(peaks.size()) >= options_.candidate_peaks && second_peak > 0) break;
  }
  result.peak_votes = peaks.empty() ? 0 : peaks[0].votes;
  result.second_peak_votes = second_peak;
  result.timings.voting = Since(t0);

  // 4. RANSAC on the matches of each peak's neighbourhood; keep the best.
  t0 = Clock::now();
  struct Hypothesis {
    bool ok = false;
    Rigid2 model;
    int inliers = 0;
    double rms = 0;
    size_t peak = 0;
  };
  std::vector<Hypothesis> hyps;
  const double max_angle = options_.max_angle_error_deg * M_PI / 180.0;
  for (size_t p = 0; p < peaks.size(); ++p) {
    std::vector<Eigen::Vector2d> src, dst;
    std::vector<double> rot;  // rotation each match implies
    for (const Vote& v : vote_list) {
      if (std::abs(v.i - peaks[p].i) > nb || std::abs(v.j - peaks[p].j) > nb) continue;
      const Keypoint& k = query.keypoints[v.query];
      const DatabaseFeature& d = db_.features[v.db];
      src.emplace_back(k.x, k.y);
      dst.emplace_back(d.x, d.y);
      rot.push_back(d.angle - k.angle);
    }
    Hypothesis h;
    h.peak = p;
    if (src.size() >= 2) {
      RansacOptions ro;
      ro.threshold = options_.ransac_threshold_px;
      ro.max_iterations = options_.ransac_iterations;
      ro.min_inliers = 2;
      ro.seed = options_.seed + p;
      const RansacResult rr = RansacRigid2(src, dst, ro);
      if (rr.success) {
        // Keep inliers whose feature orientation agrees with the fitted rotation, then refit.
        std::vector<Eigen::Vector2d> a, b;
        for (int i : rr.inliers) {
          if (AngleDistance(rot[i], rr.model.theta) > max_angle) continue;
          a.push_back(src[i]);
          b.push_back(dst[i]);
        }
        if (a.size() >= 2) {
          h.model = FitRigid2(a, b);
          double sum2 = 0;
          for (size_t i = 0; i < a.size(); ++i) sum2 += (h.model * a[i] - b[i]).squaredNorm();
          h.ok = true;
          h.inliers = static_cast<int>(a.size());
          h.rms = std::sqrt(sum2 / a.size());
        }
      }
    }
    hyps.push_back(h);
  }
  size_t best = 0;
  for (size_t i = 1; i < hyps.size(); ++i)
    if (hyps[i].inliers > hyps[best].inliers) best = i;
  // The best competing hypothesis: another pose (its frame centre 30 px away or 1.5 deg off).
  const Eigen::Vector2d centre(std::max(0, db_.frame_width - 1) * 0.5, std::max(0, db_.frame_height - 1) * 0.5);
  int second = 0;
  for (size_t i = 0; i < hyps.size(); ++i) {
    if (i == best || !hyps[i].ok || !hyps[best].ok) continue;
    const bool same = (hyps[i].model * centre - hyps[best].model * centre).norm() < 30.0 &&
                      AngleDistance(hyps[i].model.theta, hyps[best].model.theta) < 1.5 * M_PI / 180.0;
    if (!same) second = std::max(second, hyps[i].inliers);
  }

  // 5. Verdict.
  if (!hyps.empty() && hyps[best].ok) {
    const Hypothesis& h = hyps[best];
    result.map_from_frame = h.model;
    result.inliers = h.inliers;
    result.second_inliers = second;
    result.rms_px = h.rms;
    // Chance model: a wrong match's db feature lies anywhere on the map, so it falls within r of
    // where a given hypothesis puts its query feature with probability pi r^2 / area; there are
    // about area / (pi r^2) distinct positions times 2 pi / angle tolerance rotations to test.
    const double r = options_.ransac_threshold_px;
    const double disc = M_PI * r * r;
    const double lambda = result.matches * disc / map_area_px2_ * (max_angle / M_PI);
    const double log10_tests = std::log10(map_area_px2_ / disc) + std::log10(M_PI / max_angle);
    result.log10_nfa = log10_tests + Log10PoissonTail(lambda, h.inliers);
    const double nfa = std::pow(10.0, std::min(0.0, result.log10_nfa));
    result.confidence = (1.0 - nfa) * (1.0 - static_cast<double>(second) / h.inliers);
    if (h.inliers < options_.min_inliers) {
      result.reason = "too few inliers (" + std::to_string(h.inliers) + " < " + std::to_string(options_.min_inliers) + ")";
    } else if (h.rms > options_.max_rms_px) {
      result.reason = "inlier RMS too large";
    } else if (h.inliers < options_.min_distinctness * second) {
      result.reason = "ambiguous: a competing pose has " + std::to_string(second) + " inliers";
    } else if (result.log10_nfa > options_.max_log10_nfa) {
      result.reason = "not significant";
    } else {
      result.localized = true;
    }
  } else {
    result.reason = result.matches < 2 ? "no matches" : "no consistent matches";
  }
  if (votes && !peaks.empty())
    votes->peak = Eigen::Vector2d((peaks[hyps.empty() ? 0 : hyps[best].peak].i + 0.5) * options_.cell_px,
                                  (peaks[hyps.empty() ? 0 : hyps[best].peak].j + 0.5) * options_.cell_px);
  result.timings.ransac = Since(t0);
  result.timings.total = Since(t_start);
  return result;
}

cv::Mat RenderVoteHeatMap(const MapDatabase& db, const VoteMap& votes, double cell_px, int min_side) {
  double x0, y0, x1, y1;
  db.Bounds(&x0, &y0, &x1, &y1);
  const double margin = std::max(db.frame_width, db.frame_height);
  x0 -= margin, y0 -= margin, x1 += margin, y1 += margin;
  const int nx = std::max(1, static_cast<int>(std::ceil((x1 - x0) / cell_px)));
  const int ny = std::max(1, static_cast<int>(std::ceil((y1 - y0) / cell_px)));
  cv::Mat counts(ny, nx, CV_32F, cv::Scalar(0));
  for (const Eigen::Vector2f& o : votes.origins) {
    const int i = static_cast<int>(std::floor((o.x() - x0) / cell_px));
    const int j = static_cast<int>(std::floor((o.y() - y0) / cell_px));
    if (i >= 0 && j >= 0 && i < nx && j < ny) counts.at<float>(j, i) += 1.0f;
  }
  cv::Mat logc;
  cv::log(counts + 1.0f, logc);
  double lo, hi;
  cv::minMaxLoc(logc, &lo, &hi);
  cv::Mat u8;
  logc.convertTo(u8, CV_8U, hi > 0 ? 255.0 / hi : 1.0);
  cv::Mat colour;
  cv::applyColorMap(u8, colour, cv::COLORMAP_JET);
  const int zoom = std::max(1, static_cast<int>(std::ceil(static_cast<double>(min_side) / std::max(nx, ny))));
  cv::Mat big;
  cv::resize(colour, big, cv::Size(nx * zoom, ny * zoom), 0, 0, cv::INTER_NEAREST);
  const cv::Point peak(static_cast<int>((votes.peak.x() - x0) / cell_px * zoom),
                       static_cast<int>((votes.peak.y() - y0) / cell_px * zoom));
  cv::circle(big, peak, std::max(6, 3 * zoom), cv::Scalar(255, 255, 255), 2);
  return big;
}

}  // namespace mgps
