// Tracking a moving camera through the map: each frame of a sequence is localized near where the
// previous poses (or wheel odometry) predict it, with the verdict of `mgps locate`.
//
//   Predict: map_from_frame of the last pose, moved by the odometry's last_from_this when given,
//            else by the motion between the last two poses (constant velocity);
//   Search:  only the map features within search_radius_px of the predicted frame centre (a
//            grid index over the database's features), each query feature matched to its
//            `neighbours` nearest of them by brute force in the PCA space;
//   Vote, Verify, Decide: the localizer's steps (localizer.h), so a tracked pose passes the
//            same tests as a global one; it must also lie within the gate of the prediction.
// When tracking fails (no prediction, too few local features, no verdict, outside the gate),
// TrackFrame tries again on the frame deconvolved along the predicted motion; then the frame
// is localized globally (Localizer::Locate, or LocateFrame with its retries); when that fails
// too the frame is lost. The next frames are still predicted from the last pose for
// max_coast_frames frames; after that the track starts again from global localization. A jump of the camera (a kidnapped
// robot) therefore gives "global" or "lost" for that frame, never a tracked pose at the old place.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "database/localizer.h"

namespace mgps {

// The gate a tracked pose must pass: it moves the frame centre at most px from the prediction,
// map px (0 = half the map's frame diagonal), and turns it at most deg (180 = any turn: a robot
// may turn on the spot between two frames; on the concrete hard day 20 deg sent 40 more frames
// to global localization and lost one more).
struct TrackGateOptions {
  double px = 0.0;
  double deg = 180.0;
};

// TrackFrame first searches with the features of a window of the frame (the frame's aspect),
// just large enough for about target_inliers inliers as the last tracked frame gave them (its
// inliers over the share of the frame it used), centred unless the prediction puts far more map
// features that are evidence elsewhere (Place): SIFT costs about the window's share of the
// whole frame's. When the window does not localize the frame, a larger one (second_growth),
// then the whole frame follow as without it.
struct TrackWindowOptions {
  // 0 = always the whole frame. 10 against 20: the same success on the hard days of all nine
  // grounds (99.5-100 %, none wrong; wood 99.0 -> 99.5 %), less time per frame, poses a little
  // less exact (median error 1.3-2x; docs/tracking.md).
  int target_inliers = 10;
  // The window's share of the frame's area at least (a smaller one gives too few inliers when
  // part of the frame is covered or blurred), and its shorter side at least this many px.
  double min_share = 0.2;
  int min_side_px = 160;
  // When the window fails, a second one of this many times its share (placed alike) before the
  // whole frame, unless that is most of the frame; 0 = the whole frame at once. On tiles a third
  // of the windows fail (plain tile between the grout lines), and half a frame costs about half
  // of a whole one's SIFT (docs/tracking.md).
  double second_growth = 2.0;
};

struct TrackOptions {
  // Map features searched: those within this distance of the predicted frame centre, map px
  // (0 = three quarters of the map's frame diagonal: the footprint's corners and a margin for
  // the prediction's error).
  double search_radius_px = 0.0;
  // Query features the tracked search uses: the strongest by detector response (0 = all). The
  // prediction leaves few places to tell apart, so a few hundred suffice; global localization
  // uses them all.
  int max_query_features = 500;
  TrackGateOptions gate;
  // Localize globally when tracking fails (else the frame is lost at once).
  bool global_fallback = true;
  // Frames lost in a row that still get a prediction (the last pose moved on by the last
  // velocity, once per frame), so one blurred frame does not end the track; 0 = the next frame
  // after a lost one starts from global localization.
  int max_coast_frames = 3;
  // A frame whose tracked search fails is deconvolved for a motion blur along the predicted
  // motion in the image (the localizer's deblur_px and deblur_nsr; a camera that moves during
  // the exposure blurs the ground along its motion) and tracked again, before the global
  // fallback (which has the localizer's own retries). Only TrackFrame, which has the image;
  // off when the localizer's deblur_px is 0 or the prediction moves less than a pixel.
  bool deblur_along_motion = true;
  // ... and when that fails too, deconvolved for the same motion blur together with a defocus
  // of this Gaussian sigma, px (0 = not). Hard-day frames often have both (tiles: 97.0 -> 99.0 %
  // tracked with 2 px, the same with 3; 1 px gave 97.5 %; docs/tracking.md).
  double deblur_defocus_sigma_px = 2.0;
  // The window of the frame TrackFrame searches first.
  TrackWindowOptions window;

  bool Check() const;
};

enum class TrackMode { kTracked, kGlobal, kLost };
const char* TrackModeName(TrackMode mode);

struct TrackResult {
  TrackMode mode = TrackMode::kLost;
  // The verdict (of the tracked search, or of the global localization when it fell back).
  LocateResult locate;
  // Why tracking did not give the pose (empty when tracked).
  std::string fallback_reason;
  // The share of the frame's area whose features gave the pose (TrackFrame's window, else 1),
  // and that part of the frame (empty when the frame was not tracked).
  double window_share = 1.0;
  cv::Rect window;
};

class Tracker {
 public:
  // Keeps a reference to the localizer (and its database), which must outlive the tracker.
  Tracker(const Localizer& localizer, const TrackOptions& options);

  // The next frame of the sequence. last_from_this: the odometry's motion since the previous
  // frame (frame px of the previous frame from frame px of this one), when known.
  TrackResult Track(const FeatureSet& query, cv::Size frame_size, const Rigid2* last_from_this = nullptr);
  // The same for the frame's image (8- or 16-bit gray, as Localizer::ReadQueryImage gives it):
  // the tracked search on the features of a window of it (window.target_inliers), then of a
  // larger one (window.second_growth), then on the whole frame's, again on the image deblurred along the predicted motion (then for that
  // motion blur with a defocus), then Localizer::LocateFrame with its blurred-frame retries.
  // timings.features includes SIFT and the deconvolutions.
  TrackResult TrackFrame(const cv::Mat& gray, const CameraModel* camera, const Rigid2* last_from_this = nullptr);
  // Forget the past (the next frame localizes globally).
  void Reset();
  // Continue the track of another tracker (its last poses and lost frames), e.g. over the next
  // tiles of a sharded map.
  void TakeStateFrom(const Tracker& other);
  // The last pose found, if the track has one.
  const std::optional<Rigid2>& LastPose() const { return last_; }
  const Localizer& localizer() const { return localizer_; }
  // The pose the next frame is predicted at, if any.
  std::optional<Rigid2> Prediction(const Rigid2* last_from_this = nullptr) const;

 private:
  // The map features within radius_ of centre_map, in database order.
  std::vector<int> NearFeatures(const Eigen::Vector2d& centre_map) const;
  std::vector<MapMatch> SearchNear(const cv::Mat& projected, const Eigen::Vector2d& centre_map) const;
  // The window TrackFrame searches first in a frame of `size` predicted at `predicted`: its
  // share from the last frame's evidence (the whole frame when that asks for most of it),
  // placed by Place.
  cv::Rect Window(cv::Size size, const Rigid2& predicted) const;
  // A window of `share` of the frame's area at least (window.min_side_px on its shorter side;
  // the whole frame for 3/4 and more): centred, unless another position holds 1.25 times the
  // map features that are evidence (not on a pattern the map holds twice) that the prediction
  // puts in the centred one; then where they are most.
  cv::Rect Place(cv::Size size, const Rigid2& predicted, double share) const;
  // The tracked search near `predicted`: localized only when the verdict passes and the pose
  // lies within the gate (else the reason says why).
  LocateResult TrackNear(const FeatureSet& query, cv::Size frame_size, const Rigid2& predicted) const;
  // The image motion of the frame centre since the last frame, frame px (sign irrelevant), if
  // the prediction has one.
  std::optional<Eigen::Vector2d> PredictedMotion(const Rigid2* last_from_this, const Eigen::Vector2d& centre) const;
  // A frame the tracked attempts (which took `spent`) did not give: `global` localizes it when
  // global_fallback is on, else it is lost; sets out's locate and mode.
  void FallBack(const LocateTimings& spent, const std::function<LocateResult()>& global, TrackResult* out) const;
  // The track's state after a frame: the last poses, the frames coasted.
  void Advance(const TrackResult& result);

  const Localizer& localizer_;
  TrackOptions options_;
  double radius_ = 0, gate_px_ = 0;
  double cell_ = 1;
  std::unordered_map<int64_t, std::vector<int>> cells_;
  std::optional<Rigid2> last_, previous_;
  // Frames lost since the last pose.
  int coasted_ = 0;
  // The last tracked frame's inliers over the share of the frame they came from (0 = none: the
  // next frame is searched whole).
  double evidence_ = 0;
};

}  // namespace mgps
