// The map as a picture (paper Fig. "Mosaic"): frames warped by their poses into map pixels and
// blended, rendered tile by tile so memory stays bounded whatever the area (after OpenCV's
// stitching Blender: prepare a rectangle, feed frames, blend).
//
// Each output pixel samples every frame that covers it bilinearly (through the lens distortion:
// map pixel -> ideal frame pixel -> observed pixel), corrects the value by the frame's gain and
// the flat field (photometry.h), and blends them with feather weights that fall to zero at the
// frame borders, so exposure and vignetting differences leave neither seams nor a frame grid.
// Reduced levels sample 2x-reduced frame images (no aliasing). The tiled BigTIFF holds level 0
// and its reductions by two as subimages (TIFF directories), the reduced ones flagged
// NewSubfileType = FILETYPE_REDUCEDIMAGE ("tiff:subfiletype" 1 in OpenImageIO).
#pragma once

#include <algorithm>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/progress.h"
#include "core/rigid2.h"
#include "datasets/capture.h"
#include "mapping/frame_chunks.h"
#include "mapping/pairs.h"
#include "datasets/pose_table.h"
#include "stitching/photometry.h"
#include "datasets/work_dir.h"

namespace mgps {

// The preview PNG (WORK/mosaic/preview.png) and what is drawn over it.
struct MosaicPreviewOptions {
  // Output px per map px (0 = no preview).
  double scale = 0.1;
  // Largest side, px (the scale is reduced to fit).
  int max_side = 4096;
  // Overlays: frame outlines, the path through frame centres, loop-closure edges coloured by
  // their residual (green <= 0.5 px, yellow 1 px, red >= 2 px).
  bool outlines = false;
  bool path = false;
  bool loop_edges = false;
  // Overlay: the frames without a pose (poses.csv's `# unposed frame` lines), outlined in red
  // where their sequence neighbours in the map suggest they lie, with their id.
  bool unposed = true;
};

struct MosaicOptions {
  // Map (component of poses.csv) to render.
  int map = 0;
  // TIFF tile size, px (multiple of 16).
  int tile = 256;
  // Pyramid levels including the full-resolution one (0 = halve until it fits one tile).
  int levels = 0;
  // Write the tiled pyramidal BigTIFF (WORK/mosaic/mosaic.tif).
  bool tiff = true;
  MosaicPreviewOptions preview;
  // Feather width: blending weight ramps from 0 at a frame border to 1 this far inside, px.
  double feather_px = 64.0;
  // Border around the frames' footprints, map px.
  int margin_px = 8;
  // Frames kept decoded at once (memory bound: about this many frames x 1.33 x frame bytes).
  int cache_frames = 48;
  // Threads over tiles (0 = all).
  int threads = 0;
  // Photometric compensation: flat field and per-frame gains (photometry.h; its threads follow
  // `threads`).
  PhotometryOptions photometry;

  bool Check() const;
};

// Bilinear sample of an 8-bit image reduced by `factor` (1, 1/2, 1/4, ...) at the full-size
// observed pixel (x, y), clamped at the border.
inline double SampleReduced(const cv::Mat& img, double factor, double x, double y) {
  const double sx = std::clamp((x + 0.5) * factor - 0.5, 0.0, img.cols - 1.0);
  const double sy = std::clamp((y + 0.5) * factor - 0.5, 0.0, img.rows - 1.0);
  const int ix = std::min(static_cast<int>(sx), std::max(0, img.cols - 2));
  const int iy = std::min(static_cast<int>(sy), std::max(0, img.rows - 2));
  const double fx = sx - ix, fy = sy - iy;
  const int ix1 = std::min(ix + 1, img.cols - 1), iy1 = std::min(iy + 1, img.rows - 1);
  const uchar* r0 = img.ptr<uchar>(iy);
  const uchar* r1 = img.ptr<uchar>(iy1);
  return (1 - fy) * ((1 - fx) * r0[ix] + fx * r0[ix1]) + fy * ((1 - fx) * r1[ix] + fx * r1[ix1]);
}

// A frame image as the mosaic reads it: 8-bit gray (16-bit scaled down); FileError naming the
// file when it is not the camera's size.
cv::Mat ReadMosaicFrame(const std::string& path, const CameraModel& camera);

// One frame to render: its image and where it lies.
struct MosaicFrame {
  FrameId index = 0;
  std::string image_path;
  // Map pixels from ideal frame pixels (rigid for estimated maps, similarity for ground truth).
  Sim2 map_from_frame;
};

// The warping and blending engine, with a bounded frame cache. Thread-safe.
class MosaicRenderer {
 public:
  MosaicRenderer(const CameraModel& camera, std::vector<MosaicFrame> frames,
                 const MosaicOptions& options);
  ~MosaicRenderer();

  // Bounding box of all footprints plus the margin, map pixels: [x0, x0 + width) x [y0, ...).
  int x0() const { return x0_; }
  int y0() const { return y0_; }
  int width() const { return width_; }
  int height() const { return height_; }

  // Renders an output rectangle at `scale` output px per map px: output pixel (u, v) shows map
  // point (x0 + (u + 0.5) / scale - 0.5, y0 + ...), with u in [rect.x, rect.x + rect.width).
  // Returns CV_8U; *coverage (optional, CV_8U) is 255 where some frame covers the pixel.
  cv::Mat Render(double scale, const cv::Rect& rect, cv::Mat* coverage = nullptr) const;

  // Compensation applied to every sampled value (raw * gain / flat); none until set.
  void SetPhotometry(Photometry photometry) { photometry_ = std::move(photometry); }
  const Photometry& photometry() const { return photometry_; }

  // Frames decoded so far (for the memory-bound test) and the most held at once.
  size_t frames_loaded() const;
  size_t peak_cached() const;

 private:
  struct Cache;
  const cv::Mat& Level(size_t frame, int level, std::shared_ptr<const std::vector<cv::Mat>>* hold) const;

  CameraModel camera_;
  std::vector<MosaicFrame> frames_;
  std::vector<Sim2> frame_from_map_;
  std::vector<cv::Rect2d> bounds_;  // footprint boxes, map px
  MosaicOptions options_;
  Photometry photometry_;
  int x0_ = 0, y0_ = 0, width_ = 0, height_ = 0;
  std::unique_ptr<Cache> cache_;
};

struct MosaicStageOptions {
  // The capture folder and its work folder (poses.csv, graph/loops.pairs and geo_anchor.txt
  // read, mosaic/ written).
  std::string capture;
  std::string work;
  // What is rendered and how.
  MosaicOptions mosaic;
  // The TIFF's tiles to render: all (the whole stage), or part k of K, a band of every level's
  // rows of tiles (TileRowsOfPart), into WORK/mosaic/parts/ only (mosaic_parts.h).
  ChunkSelection parts;
  // With parts.chunks = K and no chunk: assemble the K parts into the stage's outputs.
  bool merge = false;

  bool Check() const;
};

struct MosaicStageSummary {
  int width = 0;
  int height = 0;
  int levels = 0;
  int tiles = 0;
  int preview_width = 0;
  int preview_height = 0;
  double seconds = 0.0;
  size_t frames = 0;
  size_t peak_cached_frames = 0;
  // Frames without a pose drawn in the preview.
  size_t unposed_drawn = 0;
  // The compensation used (empty flat / gains when off).
  Photometry photometry;
  // UTM zone of the world file written beside the TIFF ("32N"; empty: none, no geo anchor).
  std::string utm_zone;
  // Parts: the compensation was read from WORK/mosaic/parts/photometry.bin (else estimated).
  bool photometry_reused = false;
};

// Pyramid levels of a width x height mosaic (options.levels, or halved until it fits one tile).
int MosaicLevels(int width, int height, const MosaicOptions& options);

// Tile (col, row) of level `level` of the TIFF: tile x tile CV_8U, the part past the level's
// edge 0.
cv::Mat RenderMosaicTile(const MosaicRenderer& renderer, const MosaicOptions& options, int level, int col, int row);

// Where WriteMosaicTiff gets a tile (level, col, row) from: rendered, or read from the parts.
// Called from several threads at once.
using MosaicTileSource = std::function<cv::Mat(int level, int col, int row)>;

// Writes the tiled pyramidal BigTIFF at `path` through OpenImageIO (atomically). Its
// ImageDescription reads "mgps mosaic generation G map_origin X Y": the run's generation id
// (see RunMosaicStage; empty = none) and the map pixel of its pixel (0, 0).
void WriteMosaicTiff(const MosaicRenderer& renderer, const std::string& path,
                     const MosaicOptions& options, MosaicStageSummary* summary,
                     const ProgressCallback& progress = nullptr, const std::string& generation = "");
// The same for a width x height mosaic whose pixel (0, 0) is map pixel (x0, y0), its tiles from
// `tiles` (RenderMosaicTile's layout).
void WriteMosaicTiff(const MosaicTileSource& tiles, int width, int height, int x0, int y0, const std::string& path,
                     const MosaicOptions& options, MosaicStageSummary* summary,
                     const ProgressCallback& progress = nullptr, const std::string& generation = "");

// The generation id of a mosaic.tif (from its ImageDescription); empty if it has none. Throws
// FileError if OpenImageIO cannot open it.
std::string MosaicTiffGeneration(const std::string& path);

// The preview image at options.preview.scale (BGR if overlays are on, else gray). `unposed`:
// guessed placements of frames without a pose (GuessUnposed), drawn when options.preview.unposed.
cv::Mat RenderPreview(const MosaicRenderer& renderer, const std::vector<MosaicFrame>& frames,
                      const CameraModel& camera, const std::vector<FramePair>& loops,
                      const MosaicOptions& options, double* scale_used = nullptr,
                      const std::vector<MosaicFrame>& unposed = {});

// Where frames without a pose probably lie: between the nearest frames of map `map` before and
// after them in the capture (centre interpolated by sequence position, heading of the one
// before), or at the one neighbour there is; frames with no neighbour in the map are left out.
std::vector<MosaicFrame> GuessUnposed(const Capture& capture, const std::vector<FramePose>& poses,
                                      const std::vector<FrameId>& unposed, int map);

// Frames of one map from poses.csv rows.
std::vector<MosaicFrame> MosaicFramesOf(const Capture& capture, const std::vector<FramePose>& poses,
                                        int map);

// The stage: reads WORK/poses.csv (and WORK/graph/loops.pairs for edge overlays), estimates the
// photometric compensation from the frames (unless both parts are off), writes
// WORK/mosaic/mosaic.tif, WORK/mosaic/preview.png and WORK/mosaic/mosaic.txt (origin, sizes);
// for map 0 with a WORK/geo_anchor.txt (mgps georef) also WORK/mosaic/mosaic.tfw and mosaic.prj,
// the TIFF's level 0 in UTM metres (georef.h: MapWorldFile), the .tfw's checksum in the txt.
// Each file is replaced atomically, but not the three together: a run killed between them
// leaves files of two runs. So the txt, written last, ties the set together: a generation id
// new to each run, also stored in the TIFF (ImageDescription), the TIFF's size, and the
// preview's size and FNV-1a checksum; ReadMosaicInfo refuses a set that does not match. An output
// not written by this run (--no-tiff, --preview-scale 0) is removed, so none of an older run stays.
// The stage holds WORK/mosaic locked (core/folder_lock.h, exclusive): a second mosaic run into
// the same work folder fails at once with a FileError naming it.
// As a job array (stage.parts): a part run renders its band of rows of tiles of every level into
// WORK/mosaic/parts/tiles-k-of-K.tiles, holding WORK/mosaic shared and its part's lock
// exclusive (parts run side by side, never beside a whole run or the merge); the merge
// assembles the K parts into mosaic.tif and writes the rest as the whole run does (the preview is
// rendered: it is small). Both take the photometric compensation from
// WORK/mosaic/parts/photometry.bin when it holds that of these settings and poses, else estimate
// it (the estimate does not depend on the threads) and write it there for the tasks after them,
// so the merged mosaic.tif has the whole run's pixels (and bytes, but for the generation id) and
// preview.png is the whole run's file. The merge throws FileError naming a part file that is
// missing ("run mgps mosaic --chunks K --chunk k"), damaged, or of other settings or poses.
// (progress: loop "tiles").
MosaicStageSummary RunMosaicStage(const MosaicStageOptions& options, const StageProgress& progress = {});

// What the parts' tiles are made from, one `name value` line each: the rendering options, the
// compensation's and the checksums of poses.csv and frames.csv. A part is merged only with the
// same text; MosaicPhotometrySettingsText is its compensation's part.
std::string MosaicPartSettingsText(const MosaicStageOptions& options);
std::string MosaicPhotometrySettingsText(const MosaicStageOptions& options);

// WORK/mosaic/mosaic.txt as read back.
struct MosaicInfo {
  // Map pixel shown by mosaic pixel (0, 0) of level 0, and the level-0 size, px.
  int origin_x = 0;
  int origin_y = 0;
  int width = 0;
  int height = 0;
  int levels = 0;
  int tile = 0;
  size_t frames = 0;
  // Preview px per map px (0 = no preview).
  double preview_scale = 0.0;
  double mm_per_px = 0.0;
  // The run that wrote the set (16 hex digits).
  std::string generation;
  // Which files the run wrote.
  bool has_tiff = false;
  bool has_preview = false;
  // mosaic.tfw / mosaic.prj were written (a geo anchor), in UTM zone utm_zone ("32N").
  bool has_world_file = false;
  std::string utm_zone;
};

// Reads WORK/mosaic/mosaic.txt and checks the files it lists against it: mosaic.tif must carry
// its generation and size, preview.png its size and checksum. Throws FileError naming the file
// for a missing or malformed mosaic.txt (also one of an mgps before generations) and for a file
// of another run ("run mgps mosaic again").
MosaicInfo ReadMosaicInfo(const WorkDir& work);

}  // namespace mgps
