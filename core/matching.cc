#include "core/matching.h"
#include "core/options.h"

#include <iostream>

#include <opencv2/features2d.hpp>

namespace mgps {

bool MatchOptions::Check() const {
  if (!(ratio > 0 && ratio <= 1)) return OptionError("match options: ratio must be in (0, 1]");
  return true;
}

std::vector<FeatureMatch> MatchDescriptors(const cv::Mat& a, const cv::Mat& b,
                                           const MatchOptions& options) {
  std::vector<FeatureMatch> out;
  if (a.rows == 0 || b.rows < 2) return out;
  cv::BFMatcher matcher(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(a, b, knn, 2);
  std::vector<int> reverse;
  if (options.cross_check) {
    std::vector<cv::DMatch> back;
    matcher.match(b, a, back);
    reverse.assign(b.rows, -1);
    for (const cv::DMatch& m : back) reverse[m.queryIdx] = m.trainIdx;
  }
  for (const auto& k : knn) {
    if (k.size() < 2) continue;
    if (k[0].distance >= options.ratio * k[1].distance) continue;
    if (options.cross_check && reverse[k[0].trainIdx] != k[0].queryIdx) continue;
    out.push_back({k[0].queryIdx, k[0].trainIdx, k[0].distance});
  }
  return out;
}

PairFit FitFramePair(const FeatureSet& a, const FeatureSet& b, const MatchOptions& match_options,
                     const RansacOptions& ransac_options, bool similarity, const Eigen::Vector2d& centre) {
  PairFit fit;
  fit.matches = MatchDescriptors(a.descriptors, b.descriptors, match_options);
  std::vector<Eigen::Vector2d> src, dst;
  src.reserve(fit.matches.size());
  dst.reserve(fit.matches.size());
  for (const FeatureMatch& m : fit.matches) {
    const Keypoint& ka = a.keypoints[m.query];
    const Keypoint& kb = b.keypoints[m.train];
    src.emplace_back(ka.x, ka.y);
    dst.emplace_back(kb.x, kb.y);
  }
  if (!similarity) {
    fit.ransac = RansacRigid2(src, dst, ransac_options);
    fit.similarity = Sim2(fit.ransac.model);
    return fit;
  }
  const RansacSim2Result r = RansacSim2(src, dst, ransac_options);
  fit.ransac.success = r.success;
  fit.ransac.inliers = r.inliers;
  fit.ransac.rms = r.rms;
  fit.similarity = r.model;
  fit.ransac.model = RigidAtPoint(r.model, centre);
  return fit;
}

}  // namespace mgps
