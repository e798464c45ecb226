// The work folder of a capture: every file that passes between the stages, named in one place.
// A stage finds its inputs and writes its outputs through WorkDir, never by spelling a path.
//
//   WORK/features/<frame stem>.feat    mgps features (SIFT per frame; core/features.h)
//   WORK/features/settings.txt         mgps features (the SIFT settings and camera of the .feat)
//   WORK/graph/sequential.pairs (.txt) mgps match (verified pairs of consecutive frames)
//   WORK/graph/initial_poses.csv       mgps match (poses chained over those pairs)
//   WORK/graph/chunks/                 mgps match|loops --chunks K --chunk k (one chunk's pairs)
//   WORK/graph/loops.pairs (.txt)      mgps loops (verified loop-closure pairs)
//   WORK/regions/<R>.poses (.csv)      mgps optimize (one region's bundle)
//   WORK/poses.csv, WORK/database.txt  mgps link (the map: pose table, Micro-GPS list of map 0)
//   WORK/poses.tum                     mgps link --tum (map 0 as a TUM trajectory)
//   WORK/mosaic/                       mgps mosaic (mosaic.tif, preview.png, mosaic.txt)
//   WORK/mosaic/parts/                 mgps mosaic --chunks K --chunk k (one part's tiles)
//   WORK/geo_anchor.txt                mgps georef (the map on the globe)
//   WORK/map.mgpsdb                    mgps build-db (the default output)
// The folders of a run (one database's results and evaluation) are EvalDir's.
// docs/design.md section 4 and docs/stages.svg show which stage reads which.
#pragma once

#include <string>
#include <vector>

#include "core/rigid2.h"
#include "datasets/capture.h"

namespace mgps {

class WorkDir {
 public:
  explicit WorkDir(std::string root) : root_(std::move(root)) {}

  const std::string& root() const { return root_; }

  std::string FeaturesDir() const;
  // features/<image file stem>.feat
  std::string Features(const FrameRecord& frame) const;
  std::string FeatureSettings() const;

  std::string SequentialPairs() const;
  std::string InitialPoses() const;
  // graph/chunks/sequential-<chunk>-of-<chunks>.pairs (and .settings beside it)
  std::string SequentialChunkPairs(int chunks, int chunk) const;
  std::string LoopPairs() const;
  // graph/chunks/loops-<chunk>-of-<chunks>.pairs (and .settings beside it)
  std::string LoopChunkPairs(int chunks, int chunk) const;

  // regions/<region>.poses
  std::string RegionPoses(int region) const;

  std::string Poses() const;
  std::string PosesTum() const;
  std::string MicroGpsDatabase() const;

  std::string MosaicDir() const;
  std::string MosaicTiff() const;
  std::string MosaicPreview() const;
  std::string MosaicInfo() const;
  // The georeference of mosaic.tif when WORK/geo_anchor.txt exists: world file and .prj.
  std::string MosaicWorldFile() const;
  std::string MosaicProjection() const;
  // mosaic/parts/: the parts of a mosaic rendered as a job array, tiles-<chunk>-of-<chunks>.tiles,
  // and the photometric compensation they share, photometry.bin.
  std::string MosaicPartsDir() const;
  std::string MosaicPart(int chunks, int chunk) const;
  std::string MosaicPhotometry() const;

  std::string GeoAnchor() const;

  std::string Database() const;
  // The manifest of a sharded map (build-db --shard-m; database/shards.h).
  std::string ShardManifest() const;

 private:
  std::string Join(const std::string& a, const std::string& b = "") const;

  std::string root_;
};

// The output folder of `mgps eval` (--out): eval.csv (one row per query) and eval.json (the
// summary), which `mgps report` reads.
struct EvalDir {
  explicit EvalDir(std::string root) : root(std::move(root)) {}
  std::string Csv() const;
  std::string Json() const;

  std::string root;
};

// Where a stage takes the map's frame poses from (its --poses flag): the capture's ground truth
// ("truth"), a poses.csv given by path, or, when the flag is empty, WORK/poses.csv of `mgps link`.
struct MapPosesSource {
  // From a --poses flag and the work folder.
  static MapPosesSource FromFlag(const std::string& poses_flag, const std::string& work_dir);

  bool truth = false;
  // The poses.csv (empty with truth).
  std::string path;
};

// One map frame and its pose.
struct MapFramePose {
  const FrameRecord* frame = nullptr;
  // map_from_frame with the frame's scale (camera height).
  Sim2 map_from_frame;
  // The connected map it belongs to (poses.csv's component; 0 = the largest; 0 for the truth).
  int component = 0;
};

// The map poses of the capture's frames, in capture order (frames without a pose are left out).
// Throws FileError naming the file: truth asked of a capture without it; no poses.csv (saying
// which stage makes it, or to use --poses truth); a malformed poses.csv (ReadPoseTable); a pose
// of a frame the capture does not have (a poses.csv of another capture).
std::vector<MapFramePose> ReadMapPoses(const Capture& capture, const MapPosesSource& source);

}  // namespace mgps
