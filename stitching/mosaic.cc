#include "stitching/mosaic.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <list>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <tuple>
#include <unordered_map>

#include <OpenImageIO/imageio.h>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "core/image_io.h"
#include "core/options.h"
#include "core/parallel.h"
#include "datasets/work_dir.h"
#include "stitching/bundle.h"
#include "stitching/georef.h"
#include "stitching/link.h"
#include "stitching/mosaic_parts.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

std::string Hex64(uint64_t v) {
  std::ostringstream s;
  s << std::hex << std::setw(16) << std::setfill('0') << v;
  return s.str();
}

// A fresh id per mosaic run: random bits mixed with the time and the process.
std::string NewGeneration() {
  std::random_device device;
  const uint64_t bits = (uint64_t(device()) << 32) ^ device();
  const uint64_t now = static_cast<uint64_t>(std::chrono::system_clock::now().time_since_epoch().count());
  const uint64_t pid = static_cast<uint64_t>(getpid());
  return Hex64(bits ^ Fnv1a64(&now, sizeof(now), Fnv1a64(&pid, sizeof(pid))));
}

}  // namespace

bool MosaicOptions::Check() const {
  if (map < 0) return OptionError("mosaic: map must be >= 0");
  if (tile < 16 || tile % 16 != 0) return OptionError("mosaic: tile must be a multiple of 16 (TIFF), >= 16");
  if (levels < 0 || levels > 20) return OptionError("mosaic: levels must be in [0, 20]");
  if (!(preview.scale >= 0 && preview.scale <= 1)) return OptionError("mosaic: preview-scale must be in [0, 1]");
  if (preview.max_side < 16) return OptionError("mosaic: preview-max-side must be >= 16");
  if (!(feather_px > 0) || margin_px < 0 || cache_frames < 1 || threads < 0)
    return OptionError("mosaic: feather-px must be positive, margin-px >= 0, cache-frames >= 1, threads >= 0");
  return photometry.Check();
}

// LRU cache of decoded frames with their 2x-reduced levels.
struct MosaicRenderer::Cache {
  using Levels = std::vector<cv::Mat>;
  std::mutex mutex;
  std::list<size_t> lru;  // most recent first
  std::unordered_map<size_t, std::pair<std::shared_ptr<const Levels>, std::list<size_t>::iterator>> entries;
  size_t loaded = 0;
  size_t peak = 0;
};

cv::Mat ReadMosaicFrame(const std::string& path, const CameraModel& camera) {
  cv::Mat image = ReadGrayImage(path);
  if (image.cols != camera.width || image.rows != camera.height)
    throw FileError(path, "image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                              ", the camera is " + std::to_string(camera.width) + "x" + std::to_string(camera.height));
  if (image.depth() == CV_16U) image.convertTo(image, CV_8U, 1.0 / 257.0);
  return image;
}

MosaicRenderer::MosaicRenderer(const CameraModel& camera, std::vector<MosaicFrame> frames,
                               const MosaicOptions& options)
    : camera_(camera), frames_(std::move(frames)), options_(options), cache_(new Cache) {
  if (!options_.Check()) throw UsageError("mosaic: invalid options (see message above)");
  double bx0 = 1e300, by0 = 1e300, bx1 = -1e300, by1 = -1e300;
  const double w = camera_.width, h = camera_.height;
  for (const MosaicFrame& f : frames_) {
    frame_from_map_.push_back(f.map_from_frame.Inverse());
    double fx0 = 1e300, fy0 = 1e300, fx1 = -1e300, fy1 = -1e300;
    // Ideal footprint: the undistorted image border, sampled along its edges.
    for (int k = 0; k <= 16; ++k) {
      const double a = k / 16.0;
      for (const Eigen::Vector2d& d : {Eigen::Vector2d(a * w - 0.5, -0.5), Eigen::Vector2d(a * w - 0.5, h - 0.5),
                                      Eigen::Vector2d(-0.5, a * h - 0.5), Eigen::Vector2d(w - 0.5, a * h - 0.5)}) {
        const Eigen::Vector2d m = f.map_from_frame * camera_.Undistort(d);
        fx0 = std::min(fx0, m.x());
        fy0 = std::min(fy0, m.y());
        fx1 = std::max(fx1, m.x());
        fy1 = std::max(fy1, m.y());
      }
    }
    bounds_.emplace_back(fx0 - 1, fy0 - 1, fx1 - fx0 + 2, fy1 - fy0 + 2);
    bx0 = std::min(bx0, fx0);
    by0 = std::min(by0, fy0);
    bx1 = std::max(bx1, fx1);
    by1 = std::max(by1, fy1);
  }
  if (frames_.empty()) return;
  x0_ = static_cast<int>(std::floor(bx0)) - options_.margin_px;
  y0_ = static_cast<int>(std::floor(by0)) - options_.margin_px;
  width_ = static_cast<int>(std::ceil(bx1)) + options_.margin_px - x0_ + 1;
  height_ = static_cast<int>(std::ceil(by1)) + options_.margin_px - y0_ + 1;
}

MosaicRenderer::~MosaicRenderer() = default;

size_t MosaicRenderer::frames_loaded() const {
  std::lock_guard<std::mutex> lock(cache_->mutex);
  return cache_->loaded;
}
size_t MosaicRenderer::peak_cached() const {
  std::lock_guard<std::mutex> lock(cache_->mutex);
  return cache_->peak;
}

const cv::Mat& MosaicRenderer::Level(size_t frame, int level,
                                     std::shared_ptr<const std::vector<cv::Mat>>* hold) const {
  {
    std::lock_guard<std::mutex> lock(cache_->mutex);
    auto it = cache_->entries.find(frame);
    if (it != cache_->entries.end() && static_cast<int>(it->second.first->size()) > level) {
      cache_->lru.splice(cache_->lru.begin(), cache_->lru, it->second.second);
      *hold = it->second.first;
      return (**hold)[level];
    }
  }
  const cv::Mat image = ReadMosaicFrame(frames_[frame].image_path, camera_);
  auto levels = std::make_shared<std::vector<cv::Mat>>();
  levels->push_back(image);
  while (static_cast<int>(levels->size()) <= level) {
    cv::Mat down;
    cv::pyrDown(levels->back(), down);
    levels->push_back(down);
  }
  std::lock_guard<std::mutex> lock(cache_->mutex);
  auto it = cache_->entries.find(frame);
  if (it != cache_->entries.end()) {
    cache_->lru.erase(it->second.second);
    cache_->entries.erase(it);
  }
  cache_->lru.push_front(frame);
  cache_->entries[frame] = {levels, cache_->lru.begin()};
  ++cache_->loaded;
  while (cache_->entries.size() > static_cast<size_t>(options_.cache_frames)) {
    cache_->entries.erase(cache_->lru.back());
    cache_->lru.pop_back();
  }
  cache_->peak = std::max(cache_->peak, cache_->entries.size());
  *hold = levels;
  return (**hold)[level];
}

cv::Mat MosaicRenderer::Render(double scale, const cv::Rect& rect, cv::Mat* coverage) const {
  cv::Mat sum(rect.height, rect.width, CV_32F, cv::Scalar(0));
  cv::Mat wsum(rect.height, rect.width, CV_32F, cv::Scalar(0));
  // Map coordinates of output pixel (u, v): x0 + (u + 0.5) / scale - 0.5.
  auto map_x = [&](double u) { return x0_ + (u + 0.5) / scale - 0.5; };
  auto map_y = [&](double v) { return y0_ + (v + 0.5) / scale - 0.5; };
  const cv::Rect2d area(map_x(rect.x - 1), map_y(rect.y - 1), (rect.width + 2) / scale, (rect.height + 2) / scale);
  const int level = std::max(0, static_cast<int>(std::floor(std::log2(1.0 / scale) + 1e-9)));
  const double f_src = std::ldexp(1.0, -level);
  const double w = camera_.width, h = camera_.height;
  const double feather = options_.feather_px;
  const bool distort = camera_.HasDistortion();
  const bool compensate = !photometry_.flat.empty() || !photometry_.gain.empty();
  for (size_t k = 0; k < frames_.size(); ++k) {
    if ((bounds_[k] & area).area() <= 0) continue;
    std::shared_ptr<const std::vector<cv::Mat>> hold;
    const cv::Mat& img = Level(k, level, &hold);
    const Sim2& fm = frame_from_map_[k];
    const Eigen::Matrix2d a = fm.scale * Rigid2(fm.theta, 0, 0).R();
    // Only the output pixels inside the frame's footprint box.
    const cv::Rect2d& b = bounds_[k];
    const int u0 = std::max(0, static_cast<int>(std::floor((b.x - x0_ + 0.5) * scale - 0.5)) - rect.x - 1);
    const int u1 = std::min(rect.width, static_cast<int>(std::ceil((b.x + b.width - x0_ + 0.5) * scale - 0.5)) - rect.x + 2);
    const int v0 = std::max(0, static_cast<int>(std::floor((b.y - y0_ + 0.5) * scale - 0.5)) - rect.y - 1);
    const int v1 = std::min(rect.height, static_cast<int>(std::ceil((b.y + b.height - y0_ + 0.5) * scale - 0.5)) - rect.y + 2);
    for (int v = v0; v < v1; ++v) {
      float* s = sum.ptr<float>(v);
      float* ws = wsum.ptr<float>(v);
      const double my = map_y(rect.y + v);
      for (int u = u0; u < u1; ++u) {
        const Eigen::Vector2d p = a * Eigen::Vector2d(map_x(rect.x + u), my) + fm.t;
        if (p.x() < -8 || p.y() < -8 || p.x() > w + 8 || p.y() > h + 8) continue;
        const Eigen::Vector2d d = distort ? camera_.Distort(p) : p;
        const double bx = std::min(d.x() + 0.5, w - 0.5 - d.x());
        const double by = std::min(d.y() + 0.5, h - 0.5 - d.y());
        if (bx <= 0 || by <= 0) continue;
        const double weight = std::min(1.0, bx / feather) * std::min(1.0, by / feather);
        double value = SampleReduced(img, f_src, d.x(), d.y());
        if (compensate) value *= photometry_.Factor(k, d.x(), d.y());
        s[u] += static_cast<float>(weight * value);
        ws[u] += static_cast<float>(weight);
      }
    }
  }
  cv::Mat out(rect.height, rect.width, CV_8U, cv::Scalar(0));
  if (coverage) *coverage = cv::Mat(rect.height, rect.width, CV_8U, cv::Scalar(0));
  for (int v = 0; v < rect.height; ++v) {
    const float* s = sum.ptr<float>(v);
    const float* ws = wsum.ptr<float>(v);
    uchar* o = out.ptr<uchar>(v);
    for (int u = 0; u < rect.width; ++u) {
      if (ws[u] <= 0) continue;
      o[u] = cv::saturate_cast<uchar>(s[u] / ws[u]);
      if (coverage) coverage->at<uchar>(v, u) = 255;
    }
  }
  return out;
}

namespace {

// A side of the mosaic at pyramid level `level` (each level halves it, rounding up).
int LevelSide(int side, int level) { return (side + (1 << level) - 1) >> level; }

}  // namespace

int MosaicLevels(int width, int height, const MosaicOptions& options) {
  int levels = options.levels;
  if (levels == 0) {
    levels = 1;
    while (std::max(width, height) > (options.tile << (levels - 1)) && levels < 20) ++levels;
  }
  return levels;
}

cv::Mat RenderMosaicTile(const MosaicRenderer& renderer, const MosaicOptions& options, int level, int col, int row) {
  const int tile = options.tile;
  const int lw = LevelSide(renderer.width(), level), lh = LevelSide(renderer.height(), level);
  const cv::Rect r(col * tile, row * tile, std::min(tile, lw - col * tile), std::min(tile, lh - row * tile));
  cv::Mat full(tile, tile, CV_8U, cv::Scalar(0));
  renderer.Render(std::ldexp(1.0, -level), r).copyTo(full(cv::Rect(0, 0, r.width, r.height)));
  return full;
}

void WriteMosaicTiff(const MosaicRenderer& renderer, const std::string& path,
                     const MosaicOptions& options, MosaicStageSummary* summary,
                     const ProgressCallback& progress, const std::string& generation) {
  WriteMosaicTiff([&](int level, int col, int row) { return RenderMosaicTile(renderer, options, level, col, row); },
                  renderer.width(), renderer.height(), renderer.x0(), renderer.y0(), path, options, summary, progress,
                  generation);
}

void WriteMosaicTiff(const MosaicTileSource& tiles, int width, int height, int x0, int y0, const std::string& path,
                     const MosaicOptions& options, MosaicStageSummary* summary, const ProgressCallback& progress,
                     const std::string& generation) {
  const int tile = options.tile;
  const int levels = MosaicLevels(width, height, options);
  size_t total_tiles = 0;
  for (int l = 0; l < levels; ++l) {
    const int lw = LevelSide(width, l), lh = LevelSide(height, l);
    total_tiles += size_t((lw + tile - 1) / tile) * ((lh + tile - 1) / tile);
  }
  AtomicFile file(path);
  auto out = OIIO::ImageOutput::create("tiff");
  if (!out) throw FileError(path, "OpenImageIO has no TIFF writer: " + OIIO::geterror());
  if (levels > 1 && !out->supports("multiimage")) throw FileError(path, "OpenImageIO TIFF writer lacks multiple images");
  std::atomic<size_t> done{0};
  for (int l = 0; l < levels; ++l) {
    const double scale = std::ldexp(1.0, -l);
    const int lw = LevelSide(width, l), lh = LevelSide(height, l);
    OIIO::ImageSpec spec(lw, lh, 1, OIIO::TypeDesc::UINT8);
    spec.tile_width = tile;
    spec.tile_height = tile;
    spec.attribute("tiff:bigtiff", 1);
    spec.attribute("compression", "zip");
    spec.attribute("Software", "mgps mosaic");
    spec.attribute("mgps:map_origin", OIIO::string_view(std::to_string(x0) + " " + std::to_string(y0)));
    spec.attribute("mgps:scale", static_cast<float>(scale));
    // OpenImageIO's TIFF writer drops attributes it does not know; ImageDescription stays.
    spec.attribute("ImageDescription", "mgps mosaic generation " + (generation.empty() ? "none" : generation) +
                                           " map_origin " + std::to_string(x0) + " " + std::to_string(y0));
    // Each level is its own TIFF directory; reduced ones carry NewSubfileType = REDUCEDIMAGE.
    if (l > 0) spec.attribute("tiff:subfiletype", 1);
    const auto mode = l == 0 ? OIIO::ImageOutput::Create : OIIO::ImageOutput::AppendSubimage;
    if (!out->open(file.temp_path(), spec, mode))
      throw FileError(path, "cannot open for writing: " + out->geterror());
    const int tx = (lw + tile - 1) / tile, ty = (lh + tile - 1) / tile;
    // A row of tiles at a time: made in parallel, written in order (memory: one row).
    for (int row = 0; row < ty; ++row) {
      std::vector<cv::Mat> made(tx);
      ParallelFor(tx, options.threads, [&](size_t col) {
        made[col] = tiles(l, static_cast<int>(col), row);
        const size_t d = ++done;
        if (progress) progress(d, total_tiles);
      });
      for (int col = 0; col < tx; ++col)
        if (!out->write_tile(col * tile, row * tile, 0, OIIO::TypeDesc::UINT8, made[col].data))
          throw FileError(path, "cannot write a tile: " + out->geterror());
    }
  }
  if (!out->close()) throw FileError(path, "cannot finish the file: " + out->geterror());
  file.Commit();
  if (summary) {
    summary->levels = levels;
    summary->tiles = static_cast<int>(total_tiles);
  }
}

std::string MosaicTiffGeneration(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw FileError(path, "cannot open the TIFF: " + OIIO::geterror());
  std::istringstream description(in->spec().get_string_attribute("ImageDescription"));
  in->close();
  std::string a, b, key, generation;
  description >> a >> b >> key >> generation;
  if (a != "mgps" || b != "mosaic" || key != "generation" || generation == "none") return "";
  return generation;
}

std::vector<MosaicFrame> MosaicFramesOf(const Capture& capture, const std::vector<FramePose>& poses,
                                        int map) {
  const std::unordered_map<FrameId, const FrameRecord*> record = capture.FramesById();
  std::vector<MosaicFrame> frames;
  for (const FramePose& p : poses) {
    if (p.component != map) continue;
    auto it = record.find(p.index);
    if (it == record.end()) throw UsageError("mosaic: frame " + std::to_string(p.index) + " of the poses is not in the capture");
    frames.push_back({p.index, capture.ImagePath(*it->second), p.Similarity()});
  }
  return frames;
}

std::vector<MosaicFrame> GuessUnposed(const Capture& capture, const std::vector<FramePose>& poses,
                                      const std::vector<FrameId>& unposed, int map) {
  std::unordered_map<FrameId, const FramePose*> pose;
  for (const FramePose& p : poses)
    if (p.component == map) pose[p.index] = &p;
  std::unordered_map<FrameId, size_t> position;
  for (size_t k = 0; k < capture.frames.size(); ++k) position[capture.frames[k].index] = k;
  const Eigen::Vector2d c(capture.info.camera.cx, capture.info.camera.cy);
  std::vector<MosaicFrame> out;
  for (FrameId id : unposed) {
    auto at = position.find(id);
    if (at == position.end()) continue;
    const FramePose* before = nullptr;
    const FramePose* after = nullptr;
    size_t kb = 0, ka = 0;
    for (size_t k = at->second; k-- > 0;)
      if (pose.count(capture.frames[k].index)) {
        before = pose[capture.frames[k].index], kb = k;
        break;
      }
    for (size_t k = at->second + 1; k < capture.frames.size(); ++k)
      if (pose.count(capture.frames[k].index)) {
        after = pose[capture.frames[k].index], ka = k;
        break;
      }
    if (!before && !after) continue;
    const FramePose& near = before ? *before : *after;
    Rigid2 guess = near.map_from_frame;
    if (before && after) {
      const double t = double(at->second - kb) / double(ka - kb);
      const Eigen::Vector2d centre = (1 - t) * (before->map_from_frame * c) + t * (after->map_from_frame * c);
      guess.t += centre - guess * c;
    }
    out.push_back({id, capture.ImagePath(capture.frames[at->second]), Sim2(guess)});
  }
  return out;
}

cv::Mat RenderPreview(const MosaicRenderer& renderer, const std::vector<MosaicFrame>& frames,
                      const CameraModel& camera, const std::vector<FramePair>& loops,
                      const MosaicOptions& options, double* scale_used,
                      const std::vector<MosaicFrame>& unposed) {
  const double scale = std::min(options.preview.scale,
                                double(options.preview.max_side) / std::max(renderer.width(), renderer.height()));
  const int pw = std::max(1, static_cast<int>(std::ceil(renderer.width() * scale)));
  const int ph = std::max(1, static_cast<int>(std::ceil(renderer.height() * scale)));
  // Rendered in bands so that the threads share the work.
  cv::Mat gray(ph, pw, CV_8U);
  const int band = 64;
  ParallelFor((ph + band - 1) / band, options.threads, [&](size_t b) {
    const cv::Rect r(0, static_cast<int>(b) * band, pw, std::min(band, ph - static_cast<int>(b) * band));
    renderer.Render(scale, r).copyTo(gray(r));
  });
  if (scale_used) *scale_used = scale;
  const bool draw_unposed = options.preview.unposed && !unposed.empty();
  if (!options.preview.outlines && !options.preview.path && !options.preview.loop_edges && !draw_unposed) return gray;
  cv::Mat bgr;
  cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
  auto to_preview = [&](const Eigen::Vector2d& m) {
    return cv::Point2d((m.x() - renderer.x0() + 0.5) * scale - 0.5, (m.y() - renderer.y0() + 0.5) * scale - 0.5);
  };
  const double w = camera.width, h = camera.height;
  const Eigen::Vector2d centre((w - 1) / 2, (h - 1) / 2);
  const int thickness = std::max(1, static_cast<int>(std::round(std::max(pw, ph) / 1500.0)));
  // A frame's outline in the preview (its corners, clockwise from the top left).
  auto outline = [&](const MosaicFrame& f) {
    std::vector<cv::Point> poly;
    for (const Eigen::Vector2d& c : {Eigen::Vector2d(0, 0), Eigen::Vector2d(w - 1, 0), Eigen::Vector2d(w - 1, h - 1),
                                     Eigen::Vector2d(0, h - 1)})
      poly.push_back(to_preview(f.map_from_frame * c));
    return poly;
  };
  if (options.preview.outlines) {
    for (const MosaicFrame& f : frames) {
      const std::vector<cv::Point> poly = outline(f);
      cv::polylines(bgr, poly, true, cv::Scalar(255, 200, 0), thickness, cv::LINE_AA);
    }
  }
  std::unordered_map<FrameId, const MosaicFrame*> by_id;
  for (const MosaicFrame& f : frames) by_id[f.index] = &f;
  if (options.preview.loop_edges) {
    for (const FramePair& p : loops) {
      auto a = by_id.find(p.i), b = by_id.find(p.j);
      if (a == by_id.end() || b == by_id.end()) continue;
      const double rms = PairRms(p, a->second->map_from_frame, b->second->map_from_frame);
      // green (<= 0.5 px) -> yellow (1 px) -> red (>= 2 px)
      const double t = std::clamp((rms - 0.5) / 1.5, 0.0, 1.0);
      const cv::Scalar colour(0, t < 0.33 ? 255 : 255 * (1 - (t - 0.33) / 0.67), std::min(255.0, 255 * t * 3));
      cv::line(bgr, to_preview(a->second->map_from_frame * centre), to_preview(b->second->map_from_frame * centre),
               colour, thickness, cv::LINE_AA);
    }
  }
  if (draw_unposed) {
    for (const MosaicFrame& f : unposed) {
      const std::vector<cv::Point> poly = outline(f);
      cv::polylines(bgr, poly, true, cv::Scalar(0, 0, 255), thickness, cv::LINE_AA);
      cv::line(bgr, poly[0], poly[2], cv::Scalar(0, 0, 255), thickness, cv::LINE_AA);
      cv::line(bgr, poly[1], poly[3], cv::Scalar(0, 0, 255), thickness, cv::LINE_AA);
      const double font = std::max(0.4, std::max(pw, ph) / 1500.0);
      cv::putText(bgr, std::to_string(f.index), to_preview(f.map_from_frame * centre), cv::FONT_HERSHEY_SIMPLEX, font,
                  cv::Scalar(0, 0, 255), thickness, cv::LINE_AA);
    }
  }
  if (options.preview.path) {
    std::vector<cv::Point> path;
    for (const MosaicFrame& f : frames) path.push_back(to_preview(f.map_from_frame * centre));
    cv::polylines(bgr, path, false, cv::Scalar(0, 0, 255), thickness, cv::LINE_AA);
    for (const cv::Point& p : path) cv::circle(bgr, p, thickness + 1, cv::Scalar(0, 0, 255), cv::FILLED, cv::LINE_AA);
  }
  return bgr;
}

bool MosaicStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("mosaic: the capture and work folders are required");
  if (!parts.CheckWithMerge("mosaic", merge, "render one part")) return false;
  if (!parts.whole() && !mosaic.tiff) return OptionError("mosaic: --chunks renders parts of the TIFF: it needs --tiff");
  return mosaic.Check();
}

namespace {

std::string FileChecksum(const std::string& path) {
  if (!fs::exists(path)) return "none";
  const std::string bytes = ReadFileBytes(path);
  return Hex64(Fnv1a64(bytes.data(), bytes.size()));
}

// The compensation: from WORK/mosaic/parts/photometry.bin when it holds that of these settings,
// else estimated and written there (by the first task that needs it; the others then read it).
Photometry SharedPhotometry(const MosaicStageOptions& stage, const CameraModel& camera,
                            const std::vector<MosaicFrame>& frames, bool* reused) {
  const WorkDir work(stage.work);
  const std::string path = work.MosaicPhotometry();
  const std::string settings = MosaicPhotometrySettingsText(stage);
  *reused = false;
  if (fs::exists(path)) {
    try {
      std::string made_with;
      Photometry p = ReadPhotometryFile(path, &made_with);
      if (made_with == settings && (p.gain.empty() || p.gain.size() == frames.size())) {
        *reused = true;
        return p;
      }
    } catch (const FileError&) {
      // Damaged (a killed writer leaves none: it is written atomically): estimated again below.
    }
  }
  PhotometryOptions options = stage.mosaic.photometry;
  options.threads = stage.mosaic.threads;
  Photometry p = EstimatePhotometry(camera, frames, options);
  WritePhotometryFile(path, p, settings);
  return p;
}

}  // namespace

std::string MosaicPhotometrySettingsText(const MosaicStageOptions& stage) {
  const PhotometryOptions& p = stage.mosaic.photometry;
  const WorkDir work(stage.work);
  std::ostringstream t;
  t.precision(17);
  t << "# mgps mosaic: the settings of the photometric compensation\n"
    << "map " << stage.mosaic.map << "\nflat_field " << p.flat_field << "\nflat_degree " << p.flat_degree
    << "\ngains " << p.gains << "\ngrid " << p.grid << "\nmin_shared " << p.min_shared << "\nprior " << p.prior
    << "\nposes_fnv1a64 " << FileChecksum(work.Poses()) << "\nframes_fnv1a64 "
    << FileChecksum((fs::path(stage.capture) / "frames.csv").string()) << "\n";
  return t.str();
}

std::string MosaicPartSettingsText(const MosaicStageOptions& stage) {
  const MosaicOptions& o = stage.mosaic;
  std::ostringstream t;
  t.precision(17);
  t << "# mgps mosaic: the settings of the tiles\n"
    << "tile " << o.tile << "\nlevels " << o.levels << "\nfeather_px " << o.feather_px << "\nmargin_px "
    << o.margin_px << "\n";
  return t.str() + MosaicPhotometrySettingsText(stage);
}

MosaicStageSummary RunMosaicStage(const MosaicStageOptions& stage, const StageProgress& stage_progress) {
  if (!stage.Check()) throw UsageError("mosaic: invalid options (see message above)");
  const Capture capture = ReadCapture(stage.capture);
  const std::string& work_dir = stage.work;
  const MosaicOptions& options = stage.mosaic;
  const ProgressCallback progress = stage_progress.Loop("tiles");
  const auto start = std::chrono::steady_clock::now();
  const WorkDir work(work_dir);
  const std::string poses_path = work.Poses();
  if (!fs::exists(poses_path)) throw FileError(poses_path, "no such file (run mgps link first)");
  const std::vector<MosaicFrame> frames = MosaicFramesOf(capture, ReadPoseTable(poses_path), options.map);
  if (frames.empty()) throw FileError(poses_path, "no frames in map " + std::to_string(options.map));
  MosaicRenderer renderer(capture.info.camera, frames, options);
  const bool one_part = !stage.parts.whole() && !stage.merge;
  // One writer of the set at a time: a second mosaic run into this folder fails at once. Parts
  // hold the folder shared (side by side, never beside a whole run or the merge) and their own
  // part exclusive.
  const FolderLock lock(work.MosaicDir(), one_part ? FolderLock::Mode::kShared : FolderLock::Mode::kExclusive,
                        "mosaic");
  std::unique_ptr<FolderLock> part_lock;
  if (one_part)
    part_lock = std::make_unique<FolderLock>(
        work.MosaicDir(), FolderLock::Mode::kExclusive, "mosaic",
        std::string(FolderLock::kDefaultName) + "." + ChunkName(stage.parts.chunks, stage.parts.chunk));
  const int levels = MosaicLevels(renderer.width(), renderer.height(), options);
  const int chunks = stage.parts.chunks;
  const std::string part_settings = stage.parts.whole() ? std::string() : MosaicPartSettingsText(stage);

  // The merge: every part checked before anything is written.
  std::vector<std::unique_ptr<MosaicPartReader>> parts;
  for (int c = 0; c < (stage.merge ? chunks : 0); ++c) {
    const std::string path = work.MosaicPart(chunks, c);
    const std::string again =
        " (run mgps mosaic --chunks " + std::to_string(chunks) + " --chunk " + std::to_string(c) + ")";
    if (!fs::exists(path)) throw FileError(path, "no such file" + again);
    auto reader = std::make_unique<MosaicPartReader>(path);
    const MosaicPartHeader& h = reader->header();
    if (h.settings != part_settings)
      throw FileError(path, "made with other mosaic settings, poses or frames than this merge's" + again);
    if (h.chunks != chunks || h.chunk != c || h.width != renderer.width() || h.height != renderer.height() ||
        h.tile != options.tile || h.levels != levels)
      throw FileError(path, "is part " + ChunkName(h.chunks, h.chunk) + " of a " + std::to_string(h.width) + "x" +
                                std::to_string(h.height) + " mosaic, not part " + ChunkName(chunks, c) + " of this " +
                                std::to_string(renderer.width()) + "x" + std::to_string(renderer.height()) + " one" +
                                again);
    size_t expected = 0;
    for (int l = 0; l < levels; ++l) {
      const int lw = LevelSide(renderer.width(), l), lh = LevelSide(renderer.height(), l);
      const auto rows = TileRowsOfPart((lh + options.tile - 1) / options.tile, chunks, c, l);
      const int tx = (lw + options.tile - 1) / options.tile;
      expected += size_t(rows.second - rows.first) * tx;
      for (int row = rows.first; row < rows.second; ++row)
        for (int col = 0; col < tx; ++col)
          if (!reader->Has(l, col, row))
            throw FileError(path, "lacks tile " + std::to_string(col) + "," + std::to_string(row) + " of level " +
                                      std::to_string(l) + again);
    }
    if (reader->size() != expected)
      throw FileError(path, "holds " + std::to_string(reader->size()) + " tiles, its part has " +
                                std::to_string(expected) + again);
    parts.push_back(std::move(reader));
  }
  MosaicStageSummary summary;
  if (stage.parts.whole()) {
    PhotometryOptions photometry = options.photometry;
    photometry.threads = options.threads;
    renderer.SetPhotometry(EstimatePhotometry(capture.info.camera, frames, photometry));
  } else {
    renderer.SetPhotometry(SharedPhotometry(stage, capture.info.camera, frames, &summary.photometry_reused));
  }
  summary.photometry = renderer.photometry();
  summary.width = renderer.width();
  summary.height = renderer.height();
  summary.frames = frames.size();
  if (one_part) {
    // A band of every level's rows of tiles (TileRowsOfPart).
    const int k = stage.parts.chunk, tile = options.tile;
    std::vector<std::tuple<int, int, int>> mine;  // level, row, columns
    for (int l = 0; l < levels; ++l) {
      const int lw = LevelSide(renderer.width(), l), lh = LevelSide(renderer.height(), l);
      const auto rows = TileRowsOfPart((lh + tile - 1) / tile, chunks, k, l);
      for (int row = rows.first; row < rows.second; ++row) mine.emplace_back(l, row, (lw + tile - 1) / tile);
    }
    size_t total = 0, done = 0;
    for (const auto& m : mine) total += std::get<2>(m);
    MosaicPartWriter writer(work.MosaicPart(chunks, k),
                            {part_settings, chunks, k, renderer.width(), renderer.height(), tile, levels});
    for (const auto& [l, row, tx] : mine) {
      std::vector<cv::Mat> made(tx);
      ParallelFor(tx, options.threads, [&, l = l, row = row](size_t col) {
        made[col] = RenderMosaicTile(renderer, options, l, static_cast<int>(col), row);
      });
      for (int col = 0; col < tx; ++col) writer.Add(l, col, row, made[col]);
      done += tx;
      if (progress) progress(done, total);
    }
    writer.Commit();
    summary.levels = levels;
    summary.tiles = static_cast<int>(total);
    summary.peak_cached_frames = renderer.peak_cached();
    summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return summary;
  }

  auto from_parts = [&](int level, int col, int row) {
    const int lh = LevelSide(renderer.height(), level);
    const int rows = (lh + options.tile - 1) / options.tile;
    for (int c = 0; c < chunks; ++c) {
      const auto band = TileRowsOfPart(rows, chunks, c, level);
      if (row >= band.first && row < band.second) return parts[c]->Tile(level, col, row);
    }
    throw FileError(work.MosaicPartsDir(), "no part holds row " + std::to_string(row) + " of level " +
                                               std::to_string(level));
  };
  const std::string tif = work.MosaicTiff(), png = work.MosaicPreview();
  const std::string generation = NewGeneration();
  // An output this run does not write goes, so that the folder holds one run only.
  std::error_code ec;
  if (!options.tiff) fs::remove(tif, ec);
  if (!(options.preview.scale > 0)) fs::remove(png, ec);
  if (options.tiff && stage.merge)
    WriteMosaicTiff(from_parts, renderer.width(), renderer.height(), renderer.x0(), renderer.y0(), tif, options,
                    &summary, progress, generation);
  else if (options.tiff)
    WriteMosaicTiff(renderer, tif, options, &summary, progress, generation);
  // The georeference of map 0 (geo_anchor.txt is of map 0 of poses.csv) beside the TIFF: a
  // world file and its coordinate system (OpenImageIO's TIFF writer keeps no GeoTIFF tags).
  const std::optional<GeoAnchor> anchor = options.map == 0 ? ReadGeoAnchor(work.GeoAnchor()) : std::nullopt;
  std::string world_text;
  if (options.tiff && anchor) {
    const WorldFile world = MapWorldFile(*anchor, capture.info.camera.mm_per_px, renderer.x0(), renderer.y0(),
                                         renderer.width(), renderer.height());
    world_text = WorldFileText(world);
    WriteFileAtomic(work.MosaicWorldFile(), world_text);
    WriteFileAtomic(work.MosaicProjection(), UtmPrjText(world.zone, world.north));
    summary.utm_zone = std::to_string(world.zone) + (world.north ? "N" : "S");
  } else {
    fs::remove(work.MosaicWorldFile(), ec);
    fs::remove(work.MosaicProjection(), ec);
  }
  double scale = 0;
  std::string preview_bytes;
  if (options.preview.scale > 0) {
    std::vector<FramePair> loops;
    if (options.preview.loop_edges && fs::exists(work.LoopPairs())) loops = ReadPairs(work.LoopPairs()).pairs;
    std::vector<FrameId> unposed;
    if (options.preview.unposed)
      for (const UnposedFrame& u : ReadUnposedFrames(poses_path)) unposed.push_back(u.index);
    const std::vector<MosaicFrame> guessed = GuessUnposed(capture, ReadPoseTable(poses_path), unposed, options.map);
    const cv::Mat preview = RenderPreview(renderer, frames, capture.info.camera, loops, options, &scale, guessed);
    summary.unposed_drawn = guessed.size();
    WriteImage(png, preview);
    preview_bytes = ReadFileBytes(png);
    summary.preview_width = preview.cols;
    summary.preview_height = preview.rows;
  }
  // Written last: it names the run whose files are in the folder (ReadMosaicInfo checks them).
  std::ostringstream t;
  t << "# mgps mosaic of map " << options.map << ": mosaic pixel (u, v) at level L shows map pixel\n"
    << "# (origin_x + (u + 0.5) * 2^L - 0.5, origin_y + (v + 0.5) * 2^L - 0.5)\n"
    << "# generation: this run's id, also in mosaic.tif's ImageDescription; the files must match it\n"
    << "origin_x " << renderer.x0() << "\norigin_y " << renderer.y0() << "\nwidth " << renderer.width()
    << "\nheight " << renderer.height() << "\nlevels " << summary.levels << "\ntile " << options.tile
    << "\nframes " << frames.size() << "\npreview_scale " << scale << "\nmm_per_px "
    << capture.info.camera.mm_per_px << "\ngeneration " << generation << "\n";
  const Photometry& ph = summary.photometry;
  t << "flat_field " << (ph.flat.empty() ? 0 : 1) << "\nflat_corner_ratio " << ph.corner_ratio << "\ngains "
    << (ph.gain.empty() ? 0 : 1) << "\noverlap_pairs " << ph.pairs << "\noverlap_rms_before " << ph.overlap_rms_before
    << "\noverlap_rms_after " << ph.overlap_rms_after << "\n";
  if (options.tiff) t << "tif_bytes " << fs::file_size(tif) << "\n";
  if (!world_text.empty())
    t << "utm_zone " << summary.utm_zone << "\ntfw_fnv1a64 " << Hex64(Fnv1a64(world_text.data(), world_text.size())) << "\n";
  if (options.preview.scale > 0)
    t << "preview_bytes " << preview_bytes.size() << "\npreview_fnv1a64 " << Hex64(Fnv1a64(preview_bytes.data(), preview_bytes.size()))
      << "\n";
  WriteFileAtomic(work.MosaicInfo(), t.str());
  summary.peak_cached_frames = renderer.peak_cached();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

MosaicInfo ReadMosaicInfo(const WorkDir& work) {
  const std::string txt = work.MosaicInfo();
  std::istringstream in(ReadFileBytes(txt));
  std::map<std::string, std::string> value;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    std::string key, v;
    if (!(fields >> key >> v)) throw FileError(txt, "malformed line '" + line + "'");
    value[key] = v;
  }
  auto need = [&](const std::string& key) -> const std::string& {
    auto it = value.find(key);
    if (it == value.end())
      throw FileError(txt, "no '" + key + "' line" +
                               (key == "generation" ? " (written by an older mgps: run mgps mosaic again)" : ""));
    return it->second;
  };
  auto number = [&](const std::string& key) {
    const std::string& v = need(key);
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || *end) throw FileError(txt, key + ": not a number: '" + v + "'");
    return x;
  };
  MosaicInfo info;
  info.origin_x = static_cast<int>(number("origin_x"));
  info.origin_y = static_cast<int>(number("origin_y"));
  info.width = static_cast<int>(number("width"));
  info.height = static_cast<int>(number("height"));
  info.levels = static_cast<int>(number("levels"));
  info.tile = static_cast<int>(number("tile"));
  info.frames = static_cast<size_t>(number("frames"));
  info.preview_scale = number("preview_scale");
  info.mm_per_px = number("mm_per_px");
  info.generation = need("generation");
  const std::string again = "; the mosaic stage was interrupted or the files were mixed: run mgps mosaic again";
  info.has_tiff = value.count("tif_bytes") > 0;
  if (info.has_tiff) {
    const std::string tif = work.MosaicTiff();
    std::error_code ec;
    const uintmax_t bytes = fs::file_size(tif, ec);
    if (ec) throw FileError(tif, "listed by " + txt + " but cannot be read: " + ec.message());
    const std::string generation = MosaicTiffGeneration(tif);
    if (generation != info.generation)
      throw FileError(tif, "is of another mosaic run (generation " + (generation.empty() ? "none" : generation) +
                               ") than " + txt + " (" + info.generation + ")" + again);
    if (std::to_string(bytes) != need("tif_bytes"))
      throw FileError(tif, std::to_string(bytes) + " bytes, " + txt + " says " + need("tif_bytes") + again);
  }
  info.has_world_file = value.count("tfw_fnv1a64") > 0;
  if (info.has_world_file) {
    const std::string tfw = work.MosaicWorldFile();
    if (!fs::exists(tfw)) throw FileError(tfw, "listed by " + txt + " but missing" + again);
    const std::string bytes = ReadFileBytes(tfw);
    if (Hex64(Fnv1a64(bytes.data(), bytes.size())) != need("tfw_fnv1a64"))
      throw FileError(tfw, "does not match the checksum " + txt + " records" + again);
    info.utm_zone = need("utm_zone");
  }
  info.has_preview = value.count("preview_bytes") > 0;
  if (info.has_preview) {
    const std::string png = work.MosaicPreview();
    if (!fs::exists(png)) throw FileError(png, "listed by " + txt + " but missing" + again);
    const std::string bytes = ReadFileBytes(png);
    if (std::to_string(bytes.size()) != need("preview_bytes") ||
        Hex64(Fnv1a64(bytes.data(), bytes.size())) != need("preview_fnv1a64"))
      throw FileError(png, "does not match the size and checksum " + txt + " records" + again);
  }
  return info;
}

}  // namespace mgps
