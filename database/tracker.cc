#include "database/tracker.h"
#include "core/deblur.h"
#include "core/options.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <iostream>

namespace mgps {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

int64_t CellKey(int64_t gx, int64_t gy) { return (gx << 32) ^ (gy & 0xffffffff); }

// The n strongest features (by response; ties by position in the set), in their order.
FeatureSet Strongest(const FeatureSet& f, int n) {
  if (n <= 0 || static_cast<int>(f.size()) <= n) return f;
  std::vector<int> order(f.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return f.keypoints[a].response > f.keypoints[b].response; });
  order.resize(n);
  std::sort(order.begin(), order.end());
  FeatureSet out;
  out.descriptors = cv::Mat(n, f.descriptors.cols, f.descriptors.type());
  for (int k = 0; k < n; ++k) {
    out.keypoints.push_back(f.keypoints[order[k]]);
    f.descriptors.row(order[k]).copyTo(out.descriptors.row(k));
  }
  return out;
}

}  // namespace

bool TrackOptions::Check() const {
  if (!(search_radius_px >= 0 && search_radius_px < 1e7) || !(gate.px >= 0 && gate.px < 1e7))
    return OptionError("track: search-radius-px and gate-px must be in [0, 1e7)");
  if (max_coast_frames < 0) return OptionError("track: max-coast-frames must be >= 0");
  if (max_query_features < 0) return OptionError("track: max-query-features must be >= 0");
  if (!(gate.deg > 0 && gate.deg <= 180)) return OptionError("track: gate-deg must be in (0, 180]");
  if (!(deblur_defocus_sigma_px >= 0 && deblur_defocus_sigma_px <= 20))
    return OptionError("track: deblur-defocus-sigma-px must be in [0, 20] (0 = off)");
  if (window.target_inliers < 0) return OptionError("track: window-target-inliers must be >= 0 (0 = off)");
  if (!(window.min_share > 0 && window.min_share <= 1)) return OptionError("track: min-window-share must be in (0, 1]");
  if (window.min_side_px < 32) return OptionError("track: min-window-side-px must be >= 32");
  if (!(window.second_growth == 0 || (window.second_growth > 1 && window.second_growth <= 10)))
    return OptionError("track: second-window-growth must be 0 (off) or in (1, 10]");
  return true;
}

const char* TrackModeName(TrackMode mode) {
  switch (mode) {
    case TrackMode::kTracked:
      return "tracked";
    case TrackMode::kGlobal:
      return "global";
    case TrackMode::kLost:
      return "lost";
  }
  return "lost";
}

Tracker::Tracker(const Localizer& localizer, const TrackOptions& options) : localizer_(localizer), options_(options) {
  const MapDatabase& db = localizer_.database();
  const double diag = db.frame_width > 0 ? std::hypot(db.frame_width, db.frame_height) : 1000.0;
  radius_ = options_.search_radius_px > 0 ? options_.search_radius_px : 0.75 * diag;
  gate_px_ = options_.gate.px > 0 ? options_.gate.px : 0.5 * diag;
  cell_ = radius_;
  for (size_t k = 0; k < db.features.size(); ++k) {
    const DatabaseFeature& f = db.features[k];
    cells_[CellKey(static_cast<int64_t>(std::floor(f.x / cell_)), static_cast<int64_t>(std::floor(f.y / cell_)))]
        .push_back(static_cast<int>(k));
  }
}

void Tracker::TakeStateFrom(const Tracker& other) {
  last_ = other.last_;
  previous_ = other.previous_;
  coasted_ = other.coasted_;
  evidence_ = other.evidence_;
}

void Tracker::Reset() {
  last_.reset();
  previous_.reset();
  coasted_ = 0;
  evidence_ = 0;
}

cv::Rect Tracker::Window(cv::Size size, const Rigid2& predicted) const {
  const cv::Rect whole(0, 0, size.width, size.height);
  if (options_.window.target_inliers <= 0 || !(evidence_ > 0)) return whole;
  return Place(size, predicted, std::max(options_.window.min_share, options_.window.target_inliers / evidence_));
}

cv::Rect Tracker::Place(cv::Size size, const Rigid2& predicted, double share) const {
  const cv::Rect whole(0, 0, size.width, size.height);
  // Most of the frame: the whole of it (a window saves little, and a failed one costs a search).
  if (share >= 0.75) return whole;
  double side = std::sqrt(share);
  side = std::max(side, static_cast<double>(options_.window.min_side_px) / std::min(size.width, size.height));
  if (side >= 0.85) return whole;
  // Sides rounded up: the window's share is at least the one asked for.
  const int w = std::min(size.width, static_cast<int>(std::ceil(size.width * side))),
            h = std::min(size.height, static_cast<int>(std::ceil(size.height * side)));
  // Where in the frame: centred, unless another of kPlaces x kPlaces positions holds
  // kOverCentre times the map features that are evidence (not on a pattern the map holds twice)
  // that the prediction puts in the centred one; then the one holding the most (ties: the
  // nearest the centre). A pose from an off-centre window is less exact at the frame centre
  // (the hard days' median error on asphalt 0.08 px centred, 0.23 px always placed, 0.16 px at
  // 1.25), so the centre keeps what it does about as well; at 1.5 wood lost a frame more.
  constexpr int kPlaces = 5;
  constexpr double kOverCentre = 1.25;
  const MapDatabase& db = localizer_.database();
  const Rigid2 frame_from_map = predicted.Inverse();
  const Eigen::Vector2d centre(0.5 * (size.width - 1), 0.5 * (size.height - 1));
  std::vector<Eigen::Vector2d> seen;
  for (int k : NearFeatures(predicted * centre)) {
    if (!db.repeated.empty() && db.repeated[k]) continue;
    seen.push_back(frame_from_map * Eigen::Vector2d(db.features[k].x, db.features[k].y));
  }
  auto count_in = [&](const cv::Rect& r) {
    int count = 0;
    for (const Eigen::Vector2d& p : seen) count += p.x() >= r.x && p.x() < r.x + r.width && p.y() >= r.y && p.y() < r.y + r.height;
    return count;
  };
  const cv::Rect centred((size.width - w) / 2, (size.height - h) / 2, w, h);
  cv::Rect best = centred;
  int best_count = count_in(centred);
  const int centred_count = best_count;
  double best_offset = 0;
  for (int j = 0; j < kPlaces; ++j) {
    for (int i = 0; i < kPlaces; ++i) {
      const cv::Rect place((size.width - w) * i / (kPlaces - 1), (size.height - h) * j / (kPlaces - 1), w, h);
      const int count = count_in(place);
      const double offset = std::hypot(i - (kPlaces - 1) / 2.0, j - (kPlaces - 1) / 2.0);
      if (count > best_count || (count == best_count && offset < best_offset)) {
        best = place;
        best_count = count;
        best_offset = offset;
      }
    }
  }
  return best_count > kOverCentre * centred_count ? best : centred;
}

std::optional<Rigid2> Tracker::Prediction(const Rigid2* last_from_this) const {
  if (!last_) return std::nullopt;
  if (last_from_this) return *last_ * *last_from_this;
  if (!previous_) return *last_;
  // The last velocity, once per frame since the last pose.
  const Rigid2 step = previous_->Inverse() * *last_;
  Rigid2 p = *last_;
  for (int k = 0; k <= coasted_; ++k) p = p * step;
  return p;
}

std::vector<int> Tracker::NearFeatures(const Eigen::Vector2d& centre_map) const {
  const MapDatabase& db = localizer_.database();
  std::vector<int> near;
  const int64_t gx = static_cast<int64_t>(std::floor(centre_map.x() / cell_));
  const int64_t gy = static_cast<int64_t>(std::floor(centre_map.y() / cell_));
  for (int64_t dy = -1; dy <= 1; ++dy) {
    for (int64_t dx = -1; dx <= 1; ++dx) {
      auto it = cells_.find(CellKey(gx + dx, gy + dy));
      if (it == cells_.end()) continue;
      for (int k : it->second) {
        const DatabaseFeature& f = db.features[k];
        if (std::hypot(f.x - centre_map.x(), f.y - centre_map.y()) <= radius_) near.push_back(k);
      }
    }
  }
  std::sort(near.begin(), near.end());
  return near;
}

std::vector<MapMatch> Tracker::SearchNear(const cv::Mat& projected, const Eigen::Vector2d& centre_map) const {
  const MapDatabase& db = localizer_.database();
  const std::vector<int> near = NearFeatures(centre_map);
  std::vector<MapMatch> matches;
  if (near.empty()) return matches;
  const int k_best = std::max(1, std::min<int>(localizer_.options().search.neighbours, static_cast<int>(near.size())));
  const int dims = projected.cols;
  const size_t n = near.size();
  // The near descriptors one dimension after another, so that the distances to all of them
  // are summed in one pass per dimension (the same sums, in the same order, as one by one).
  std::vector<float> columns(n * dims);
  for (size_t i = 0; i < n; ++i) {
    const float* b = db.descriptors.ptr<float>(near[i]);
    for (int d = 0; d < dims; ++d) columns[d * n + i] = b[d];
  }
  std::vector<float> d2(n);
  // The k_best nearest so far, by distance and then position (as a sort of all would give).
  std::vector<std::pair<float, int>> best;
  best.reserve(k_best + 1);
  for (int q = 0; q < projected.rows; ++q) {
    const float* a = projected.ptr<float>(q);
    std::fill(d2.begin(), d2.end(), 0.0f);
    for (int d = 0; d < dims; ++d) {
      const float ad = a[d];
      const float* c = columns.data() + d * n;
      float* out = d2.data();
      for (size_t i = 0; i < n; ++i) {
        const float e = ad - c[i];
        out[i] += e * e;
      }
    }
    best.clear();
    for (size_t i = 0; i < n; ++i) {
      // Later positions lose ties: only a strictly smaller distance displaces the k-th.
      if (static_cast<int>(best.size()) == k_best && !(d2[i] < best.back().first)) continue;
      const std::pair<float, int> entry(d2[i], near[i]);
      best.insert(std::upper_bound(best.begin(), best.end(), entry), entry);
      if (static_cast<int>(best.size()) > k_best) best.pop_back();
    }
    for (const auto& [distance2, k] : best) matches.push_back({q, k, std::sqrt(distance2)});
  }
  return matches;
}

LocateResult Tracker::TrackNear(const FeatureSet& query, cv::Size frame_size, const Rigid2& predicted) const {
  LocateResult r;
  const Eigen::Vector2d centre = localizer_.FrameCentre(query, frame_size);
  r.features = static_cast<int>(query.size());
  if (query.size() < 2) {
    r.reason = "too few features in the query";
    return r;
  }
  auto t0 = Clock::now();
  const FeatureSet strongest = Strongest(query, options_.max_query_features);
  const cv::Mat projected = localizer_.Project(strongest);
  r.timings.projection = Since(t0);
  t0 = Clock::now();
  const std::vector<MapMatch> matches = SearchNear(projected, predicted * centre);
  r.timings.search = Since(t0);
  r.matches = static_cast<int>(matches.size());
  t0 = Clock::now();
  const VoteResult vote = localizer_.Vote(strongest, matches, centre);
  r.peak_votes = vote.peaks.empty() ? 0 : vote.peaks[0].votes;
  r.second_peak_votes = vote.second_peak_votes;
  r.timings.voting = Since(t0);
  t0 = Clock::now();
  if (matches.empty()) {
    r.reason = "no map features near the prediction";
  } else {
    localizer_.Decide(matches, localizer_.VerifyPeaks(strongest, matches, vote, centre), centre, &r);
  }
  r.timings.ransac = Since(t0);
  r.timings.total = r.timings.projection + r.timings.search + r.timings.voting + r.timings.ransac;
  if (r.localized) {
    const double moved = (r.map_from_frame * centre - predicted * centre).norm();
    const double turned = AngleDistance(r.map_from_frame.theta, predicted.theta);
    if (moved > gate_px_ || turned > options_.gate.deg * M_PI / 180.0) {
      r.localized = false;
      r.reason = "outside the gate of the prediction";
    }
  }
  return r;
}

std::optional<Eigen::Vector2d> Tracker::PredictedMotion(const Rigid2* last_from_this,
                                                        const Eigen::Vector2d& centre) const {
  if (!last_) return std::nullopt;
  if (last_from_this) return Eigen::Vector2d(*last_from_this * centre - centre);
  if (!previous_) return std::nullopt;
  const Rigid2 step = previous_->Inverse() * *last_;
  return Eigen::Vector2d(step * centre - centre);
}

void Tracker::FallBack(const LocateTimings& spent, const std::function<LocateResult()>& global,
                       TrackResult* out) const {
  if (options_.global_fallback) {
    out->locate = global();
    // The failed tracked attempts count too.
    out->locate.timings += spent;
  } else {
    out->locate = LocateResult();
    out->locate.reason = out->fallback_reason;
  }
  out->mode = out->locate.localized ? TrackMode::kGlobal : TrackMode::kLost;
}

void Tracker::Advance(const TrackResult& out) {
  if (out.locate.localized) {
    // The velocity over the frames since the last pose, per frame (none after a global fix, or
    // when frames were lost in between: predict from this pose alone).
    previous_ = out.mode == TrackMode::kTracked && coasted_ == 0 ? last_ : std::nullopt;
    last_ = out.locate.map_from_frame;
    coasted_ = 0;
  } else if (last_ && coasted_ < options_.max_coast_frames) {
    ++coasted_;
  } else {
    Reset();
  }
}

TrackResult Tracker::Track(const FeatureSet& query, cv::Size frame_size, const Rigid2* last_from_this) {
  TrackResult out;
  const auto t_start = Clock::now();
  const std::optional<Rigid2> predicted = Prediction(last_from_this);
  if (!predicted) {
    out.fallback_reason = "no prediction";
  } else {
    out.locate = TrackNear(query, frame_size, *predicted);
    if (out.locate.localized) out.mode = TrackMode::kTracked;
    else out.fallback_reason = out.locate.reason;
  }
  if (out.mode != TrackMode::kTracked)
    FallBack(out.locate.timings, [&] { return localizer_.Locate(query, nullptr, frame_size); }, &out);
  Advance(out);
  evidence_ = out.mode == TrackMode::kTracked ? out.locate.inliers : 0.0;
  out.locate.timings.total = Since(t_start);
  return out;
}

TrackResult Tracker::TrackFrame(const cv::Mat& gray, const CameraModel* camera, const Rigid2* last_from_this) {
  TrackResult out;
  const auto t_start = Clock::now();
  const LocateOptions& lo = localizer_.options();
  const std::optional<Rigid2> predicted = Prediction(last_from_this);
  LocateTimings spent;
  double t_features = 0;
  // Each tracked attempt near the prediction adds to the chance count (as the localizer's
  // retries count theirs): the n-th passes with log10 NFA + log10 n within the verdict's bound.
  int attempts = 0;
  auto attempt = [&](const FeatureSet& features) {
    LocateResult r = TrackNear(features, gray.size(), *predicted);
    spent += r.timings;
    ++attempts;
    if (r.localized && r.log10_nfa + std::log10(static_cast<double>(attempts)) > lo.verdict.max_log10_nfa) {
      r.localized = false;
      r.reason = "not significant after " + std::to_string(attempts) + " tracked attempts";
    }
    return r;
  };
  // The windows first, when the last frame's evidence says a part of this one suffices.
  std::vector<cv::Rect> windows;
  if (predicted) {
    const cv::Rect first = Window(gray.size(), *predicted);
    if (first.area() < static_cast<int>(gray.total())) {
      windows.push_back(first);
      // A failed window is followed by a larger one before the whole frame.
      const double share = static_cast<double>(first.area()) / gray.total();
      if (options_.window.second_growth > 1) {
        const cv::Rect second = Place(gray.size(), *predicted, options_.window.second_growth * share);
        if (second.area() < static_cast<int>(gray.total())) windows.push_back(second);
      }
    }
  }
  for (const cv::Rect& window : windows) {
    auto t0 = Clock::now();
    const FeatureSet part = QueryFeatures(gray, lo.sift, camera, window);
    t_features += Since(t0);
    LocateResult r = attempt(part);
    if (r.localized) {
      out.locate = r;
      out.mode = TrackMode::kTracked;
      out.window_share = static_cast<double>(window.area()) / gray.total();
      out.window = window;
      break;
    }
  }
  FeatureSet query;
  if (out.mode != TrackMode::kTracked) {
    auto t0 = Clock::now();
    query = QueryFeatures(gray, lo.sift, camera);
    t_features += Since(t0);
  }
  if (out.mode == TrackMode::kTracked) {
    // Tracked on the window.
  } else if (!predicted) {
    out.fallback_reason = "no prediction";
  } else {
    out.locate = attempt(query);
    if (out.locate.localized) out.mode = TrackMode::kTracked;
    else out.fallback_reason = out.locate.reason;
    const std::optional<Eigen::Vector2d> motion =
        PredictedMotion(last_from_this, localizer_.FrameCentre(query, gray.size()));
    if (out.mode != TrackMode::kTracked && options_.deblur_along_motion && lo.retry.deblur_px > 0 && motion &&
        motion->norm() >= 1.0) {
      // The motion blur alone, then with a defocus.
      const cv::Mat line = LineBlurKernel(motion->normalized(), lo.retry.deblur_px);
      std::vector<cv::Mat> kernels = {line};
      if (options_.deblur_defocus_sigma_px > 0) kernels.push_back(DefocusKernel(line, options_.deblur_defocus_sigma_px));
      for (size_t k = 0; k < kernels.size() && out.mode != TrackMode::kTracked; ++k) {
        auto t0 = Clock::now();
        const cv::Mat sharp = RemoveBlur(gray, kernels[k], lo.retry.deblur_nsr);
        const FeatureSet sharp_query = QueryFeatures(sharp, lo.sift, camera);
        t_features += Since(t0);
        LocateResult retry = attempt(sharp_query);
        if (retry.localized) {
          const double deg = std::atan2(motion->y(), motion->x()) * 180.0 / M_PI;
          retry.deblur_deg = deg < 0 ? deg + 180.0 : (deg >= 180.0 ? deg - 180.0 : deg);
          out.locate = retry;
          out.mode = TrackMode::kTracked;
        }
      }
    }
  }
  if (out.mode != TrackMode::kTracked) {
    // The global search extracts the frame as locate does (LocateOptions::QuerySift): the
    // tracked search keeps the map's keypoint rule, since its smaller area lets more chance
    // matches through from the further-filled keypoints of a blurred, noisy frame (a wrong pose
    // in Tracking.AFrameBlurredAlongTheMotion... with them). Where the rules agree, the frame's
    // features are reused.
    const bool same_rule = SameSiftSettings(lo.QuerySift(), lo.sift);
    FallBack(spent, [&] { return localizer_.LocateFrame(gray, camera, nullptr, same_rule ? &query : nullptr); },
             &out);
  } else {
    out.locate.timings = spent;
  }
  if (out.mode == TrackMode::kTracked && out.window.empty()) out.window = cv::Rect(0, 0, gray.cols, gray.rows);
  Advance(out);
  evidence_ = out.mode == TrackMode::kTracked ? out.locate.inliers / out.window_share : 0.0;
  out.locate.timings.features += t_features;
  out.locate.timings.total = Since(t_start);
  return out;
}

}  // namespace mgps
