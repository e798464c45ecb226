#include "database/repeats.h"

#include <iostream>
#include <mutex>

#include "core/options.h"
#include "core/parallel.h"

namespace mgps {

bool RepeatCheckOptions::Check() const {
  if (!(margin_px >= 0)) return OptionError("repeat check: margin_px must be >= 0");
  if (threads < 0) return OptionError("repeat check: threads must be >= 0");
  return locate.Check();
}

RepeatCheckSummary MarkRepeats(MapDatabase* db, const FeatureLoader& load, const RepeatCheckOptions& options,
                               const ProgressCallback& progress) {
  RepeatCheckSummary summary;
  db->repeated.assign(db->features.size(), 0);
  if (db->features.empty() || db->images.size() < 2) return summary;
  const Localizer localizer(*db, options.locate);
  const cv::Size frame(db->frame_width, db->frame_height);
  const double m = options.margin_px;
  std::vector<std::vector<uint32_t>> found(db->images.size());
  std::mutex mutex;
  size_t done = 0;
  ParallelFor(db->images.size(), options.threads, [&](size_t i) {
    const FeatureSet query = load(i);
    if (query.size() >= 2) {
      const Eigen::Vector2d centre = localizer.FrameCentre(query, frame);
      const Sim2 frame_from_map = db->images[i].map_from_frame.Inverse();
      const double w = frame.width > 0 ? frame.width : 2 * centre.x(), h = frame.height > 0 ? frame.height : 2 * centre.y();
      // Leave out the database features inside this image's own footprint.
      std::vector<MapMatch> matches;
      for (const MapMatch& mm : localizer.Search(query, localizer.Project(query))) {
        const DatabaseFeature& d = db->features[mm.db];
        const Eigen::Vector2d p = frame_from_map * Eigen::Vector2d(d.x, d.y);
        if (p.x() >= -m && p.y() >= -m && p.x() <= w + m && p.y() <= h + m) continue;
        matches.push_back(mm);
      }
      // Every peak whose hypothesis would pass the verdict alone (a copy, however many there
      // are) marks its inliers.
      const VoteResult vr = localizer.Vote(query, matches, centre, nullptr);
      for (const PoseHypothesis& h : localizer.VerifyPeaks(query, matches, vr, centre)) {
        LocateResult result;
        result.matches = static_cast<int>(matches.size());
        localizer.Decide(matches, {h}, centre, &result);
        if (result.localized)
          for (int k : h.inliers) found[i].push_back(static_cast<uint32_t>(matches[k].db));
      }
    }
    std::lock_guard<std::mutex> lock(mutex);
    ++done;
    if (progress) progress(done, db->images.size());
  });
  for (const std::vector<uint32_t>& f : found) {
    summary.images_repeated += !f.empty();
    for (uint32_t d : f) db->repeated[d] = 1;
  }
  for (uint8_t r : db->repeated) summary.features_repeated += r;
  return summary;
}

}  // namespace mgps

