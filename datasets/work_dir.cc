#include "datasets/work_dir.h"

#include <filesystem>
#include <map>

#include "core/error.h"
#include "datasets/pose_table.h"

namespace mgps {
namespace fs = std::filesystem;

std::string WorkDir::Join(const std::string& a, const std::string& b) const {
  fs::path p = fs::path(root_) / a;
  if (!b.empty()) p /= b;
  return p.string();
}

std::string WorkDir::FeaturesDir() const { return Join("features"); }
std::string WorkDir::Features(const FrameRecord& frame) const {
  return Join("features", fs::path(frame.file).stem().string() + ".feat");
}
std::string WorkDir::FeatureSettings() const { return Join("features", "settings.txt"); }
std::string WorkDir::SequentialPairs() const { return Join("graph", "sequential.pairs"); }
std::string WorkDir::InitialPoses() const { return Join("graph", "initial_poses.csv"); }
std::string WorkDir::SequentialChunkPairs(int chunks, int chunk) const {
  return Join("graph", "chunks/sequential-" + std::to_string(chunk) + "-of-" + std::to_string(chunks) + ".pairs");
}
std::string WorkDir::LoopPairs() const { return Join("graph", "loops.pairs"); }
std::string WorkDir::LoopChunkPairs(int chunks, int chunk) const {
  return Join("graph", "chunks/loops-" + std::to_string(chunk) + "-of-" + std::to_string(chunks) + ".pairs");
}
std::string WorkDir::RegionPoses(int region) const { return Join("regions", std::to_string(region) + ".poses"); }
std::string WorkDir::Poses() const { return Join("poses.csv"); }
std::string WorkDir::PosesTum() const { return Join("poses.tum"); }
std::string WorkDir::MicroGpsDatabase() const { return Join("database.txt"); }
std::string WorkDir::MosaicDir() const { return Join("mosaic"); }
std::string WorkDir::MosaicTiff() const { return Join("mosaic", "mosaic.tif"); }
std::string WorkDir::MosaicPreview() const { return Join("mosaic", "preview.png"); }
std::string WorkDir::MosaicInfo() const { return Join("mosaic", "mosaic.txt"); }
std::string WorkDir::MosaicWorldFile() const { return Join("mosaic", "mosaic.tfw"); }
std::string WorkDir::MosaicProjection() const { return Join("mosaic", "mosaic.prj"); }
std::string WorkDir::MosaicPartsDir() const { return Join("mosaic", "parts"); }
std::string WorkDir::MosaicPart(int chunks, int chunk) const {
  return Join("mosaic", "parts/tiles-" + std::to_string(chunk) + "-of-" + std::to_string(chunks) + ".tiles");
}
std::string WorkDir::MosaicPhotometry() const { return Join("mosaic", "parts/photometry.bin"); }
std::string WorkDir::GeoAnchor() const { return Join("geo_anchor.txt"); }
std::string WorkDir::Database() const { return Join("map.mgpsdb"); }
std::string WorkDir::ShardManifest() const { return Join("map.mgpsshards"); }

std::string EvalDir::Csv() const { return (fs::path(root) / "eval.csv").string(); }
std::string EvalDir::Json() const { return (fs::path(root) / "eval.json").string(); }

MapPosesSource MapPosesSource::FromFlag(const std::string& poses_flag, const std::string& work_dir) {
  MapPosesSource s;
  if (poses_flag == "truth") {
    s.truth = true;
  } else if (!poses_flag.empty()) {
    s.path = poses_flag;
  } else if (!work_dir.empty()) {
    s.path = WorkDir(work_dir).Poses();
  }
  return s;
}

std::vector<MapFramePose> ReadMapPoses(const Capture& capture, const MapPosesSource& source) {
  std::vector<MapFramePose> out;
  if (source.truth) {
    if (!capture.HasTruth())
      throw FileError((fs::path(capture.dir) / "frames.csv").string(),
                      "--poses truth: the capture has no ground-truth poses");
    for (const FrameRecord& f : capture.frames) out.push_back({&f, f.TruthSimilarity(), 0});
    return out;
  }
  if (source.path.empty()) throw UsageError("no map poses: give the work folder (its poses.csv) or --poses");
  if (!fs::exists(source.path))
    throw FileError(source.path,
                    "no map poses yet (run the mapping stages up to mgps link, or use the capture's ground "
                    "truth with --poses truth)");
  std::map<FrameId, const FramePose*> pose_of;
  const std::vector<FramePose> table = ReadPoseTable(source.path);
  for (const FramePose& p : table) pose_of[p.index] = &p;
  for (const FrameRecord& f : capture.frames) {
    auto it = pose_of.find(f.index);
    if (it == pose_of.end()) continue;
    out.push_back({&f, it->second->Similarity(), it->second->component});
    pose_of.erase(it);
  }
  if (!pose_of.empty())
    throw FileError(source.path, "frame " + std::to_string(pose_of.begin()->first) + " is not in the capture " +
                                     capture.dir + " (poses of another capture?)");
  return out;
}

}  // namespace mgps
