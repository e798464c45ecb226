#include "database/map_database.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <fstream>
#include <iostream>
#include <numeric>
#include <sstream>
#include <unordered_set>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/parallel.h"
#include "database/persistence.h"
#include "database/sampling.h"

namespace mgps {
namespace {

constexpr char kDbMagic[8] = {'M', 'G', 'P', 'S', 'M', 'P', 'D', 'B'};
constexpr uint32_t kDbVersion = 6;
constexpr uint32_t kDbOldestVersion = 1;

// Largest magnitude of a basis, quantization or descriptor value: projected SIFT descriptors
// (unit vectors) are below 2; anything near this is a hostile or corrupt file.
constexpr double kMaxDescriptorValue = 1e6;
// Largest image scale (camera height change) a database may hold.
constexpr double kMaxImageScale = 100.0;

bool FiniteWithin(double v, double bound) { return std::isfinite(v) && std::abs(v) <= bound; }

// Throws FileError(path, "WHAT[i] ...") for the first value that is not finite within bound.
void CheckValues(const std::string& path, const float* v, size_t n, double bound, const std::string& what) {
  for (size_t i = 0; i < n; ++i)
    if (!FiniteWithin(v[i], bound))
      throw FileError(path, what + " value " + std::to_string(i) + " is " + std::to_string(v[i]) +
                                " (must be finite, |v| <= " + std::to_string(static_cast<long long>(bound)) + ")");
}

// A feature's pose in its own frame: ideal px, radians, diameter px.
struct FramePose {
  double x = 0, y = 0, angle = 0, scale = 1;
};

constexpr double kTwoPi = 6.283185307179586;

// The decoded map pose of feature i of `codes`, seen in image `image`.
DatabaseFeature DecodePose(const MapDatabase::PoseCodes& c, size_t i, const DatabaseImage& im, uint32_t image) {
  const Eigen::Vector2d p = im.map_from_frame * Eigen::Vector2d(c.origin_x + c.step_px * c.x[i], c.origin_y + c.step_px * c.y[i]);
  DatabaseFeature f;
  f.x = static_cast<float>(p.x());
  f.y = static_cast<float>(p.y());
  f.angle = static_cast<float>(WrapAngle(im.map_from_frame.theta + c.angle[i] * (kTwoPi / 65536.0) - 0.5 * kTwoPi));
  f.scale = static_cast<float>(im.map_from_frame.scale * std::exp(c.log_scale_origin + c.log_scale_step * c.scale[i]));
  f.image = image;
  return f;
}

// Quantizes frame poses over their own range (positions on one step for x and y, 16 bits;
// angles on 16 bits; log diameters on 8 bits).
MapDatabase::PoseCodes EncodePoses(const std::vector<FramePose>& poses) {
  MapDatabase::PoseCodes c;
  if (poses.empty()) return c;
  double x0 = poses[0].x, x1 = x0, y0 = poses[0].y, y1 = y0;
  double s0 = std::log(poses[0].scale), s1 = s0;
  for (const FramePose& p : poses) {
    x0 = std::min(x0, p.x), x1 = std::max(x1, p.x);
    y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
    s0 = std::min(s0, std::log(p.scale)), s1 = std::max(s1, std::log(p.scale));
  }
  c.origin_x = x0;
  c.origin_y = y0;
  c.step_px = std::max(x1 - x0, y1 - y0) > 0 ? std::max(x1 - x0, y1 - y0) / 65535.0 : 1.0;
  c.log_scale_origin = s0;
  c.log_scale_step = s1 > s0 ? (s1 - s0) / 255.0 : 1.0;
  auto code = [](double v, double hi) { return std::min(hi, std::max(0.0, std::round(v))); };
  for (const FramePose& p : poses) {
    c.x.push_back(static_cast<uint16_t>(code((p.x - c.origin_x) / c.step_px, 65535)));
    c.y.push_back(static_cast<uint16_t>(code((p.y - c.origin_y) / c.step_px, 65535)));
    const double a = std::round((WrapAngle(p.angle) + 0.5 * kTwoPi) * (65536.0 / kTwoPi));
    c.angle.push_back(static_cast<uint16_t>(static_cast<int64_t>(a) & 0xffff));
    c.scale.push_back(static_cast<uint8_t>(code((std::log(p.scale) - c.log_scale_origin) / c.log_scale_step, 255)));
  }
  return c;
}

}  // namespace

std::string DescriptorEncodingName(DescriptorEncoding e) {
  return e == DescriptorEncoding::kUint8 ? "uint8" : "float32";
}

DescriptorEncoding ParseDescriptorEncoding(const std::string& name) {
  if (name == "float32" || name == "float") return DescriptorEncoding::kFloat32;
  if (name == "uint8" || name == "u8") return DescriptorEncoding::kUint8;
  throw UsageError("--encoding: expected float32 or uint8, got '" + name + "'");
}

int MapDatabase::GroupOfScale(float s) const {
  return static_cast<int>(std::upper_bound(group_cuts.begin(), group_cuts.end(), s) - group_cuts.begin());
}

void MapDatabase::Bounds(double* x0, double* y0, double* x1, double* y1) const {
  *x0 = *y0 = 0;
  *x1 = *y1 = 0;
  if (features.empty()) return;
  *x0 = *x1 = features[0].x;
  *y0 = *y1 = features[0].y;
  for (const DatabaseFeature& f : features) {
    *x0 = std::min<double>(*x0, f.x);
    *y0 = std::min<double>(*y0, f.y);
    *x1 = std::max<double>(*x1, f.x);
    *y1 = std::max<double>(*y1, f.y);
  }
}

double MapDatabase::CoveredAreaM2() const { return CoveredAreaM2(nullptr); }

double MapDatabase::CoveredAreaM2(const std::function<bool(double x, double y)>& keep) const {
  // Union of the image footprints rasterised on 10 mm cells (cell centres inside a footprint).
  if (frame_width <= 0 || frame_height <= 0 || images.empty()) return 0.0;
  const double cell = 10.0 / mm_per_px;
  std::unordered_set<int64_t> cells;
  const Eigen::Vector2d corners[4] = {{-0.5, -0.5},
                                      {frame_width - 0.5, -0.5},
                                      {-0.5, frame_height - 0.5},
                                      {frame_width - 0.5, frame_height - 0.5}};
  for (const DatabaseImage& im : images) {
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const Eigen::Vector2d& c : corners) {
      const Eigen::Vector2d p = im.map_from_frame * c;
      x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y());
      x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
    }
    const Sim2 frame_from_map = im.map_from_frame.Inverse();
    for (int64_t j = static_cast<int64_t>(std::floor(y0 / cell)); j <= static_cast<int64_t>(std::floor(y1 / cell)); ++j) {
      for (int64_t i = static_cast<int64_t>(std::floor(x0 / cell)); i <= static_cast<int64_t>(std::floor(x1 / cell)); ++i) {
        const Eigen::Vector2d c((i + 0.5) * cell, (j + 0.5) * cell);
        if (keep && !keep(c.x(), c.y())) continue;
        const Eigen::Vector2d q = frame_from_map * c;
        if (q.x() >= -0.5 && q.y() >= -0.5 && q.x() <= frame_width - 0.5 && q.y() <= frame_height - 0.5)
          cells.insert(static_cast<int64_t>((static_cast<uint64_t>(j) << 32) | (static_cast<uint64_t>(i) & 0xffffffffull)));
      }
    }
  }
  return cells.size() * 1e-4;
}

bool BuildDbOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "build-db: " << what << "\n";
    return false;
  };
  if (features_per_image < 0) return fail("features_per_image must be >= 0 (0 = by bytes_per_image)");
  if (features_per_image == 0 && bytes_per_image < 64) return fail("bytes_per_image must be >= 64");
  if (sampling != "random" && sampling != "strongest" && sampling != "persistent")
    return fail("sampling must be random, strongest or persistent");
  if (!persistence.Check()) return false;
  if (dims < 1 || dims > 128) return fail("dims must be in [1, 128]");
  if (scale_groups < 1 || scale_groups > 1000) return fail("scale_groups must be in [1, 1000]");
  if (encoding != "float32" && encoding != "float" && encoding != "uint8" && encoding != "u8")
    return fail("encoding must be float32 or uint8");
  if (threads < 0) return fail("threads must be >= 0");
  return sift.Check();
}

int BuildDbOptions::FeaturesPerImage() const {
  if (features_per_image > 0) return features_per_image;
  const bool u8 = ParseDescriptorEncoding(encoding) == DescriptorEncoding::kUint8;
  const int per_feature = 7 + dims * (u8 ? 1 : 4);  // compact pose + descriptor
  return std::max(1, (bytes_per_image - 2 * scale_groups) / per_feature);  // less the image's group counts
}

MapDatabase BuildMapDatabase(const std::vector<DatabaseSource>& sources, const FeatureLoader& load,
                             const PcaBasis& basis, const BuildDbOptions& options,
                             const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("build-db: invalid options (see message above)");
  if (basis.max_dims() < options.dims)
    throw UsageError("build-db: the basis has " + std::to_string(basis.max_dims()) +
                     " components, fewer than --dims " + std::to_string(options.dims));
  MapDatabase db;
  db.dims = options.dims;
  db.encoding = ParseDescriptorEncoding(options.encoding);
  db.features_per_image = options.FeaturesPerImage();
  db.seed = options.seed;
  db.basis = basis.Truncated(options.dims);
  db.sift = options.sift;

  struct PerImage {
    std::vector<DatabaseFeature> features;
    std::vector<FramePose> frame_poses;
    cv::Mat descriptors;
  };
  std::vector<PerImage> per_image(sources.size());
  std::vector<std::vector<int>> redetections;
  if (options.sampling == "persistent") redetections = CountRedetections(sources, load, options.persistence, options.threads);
  ParallelForWithProgress(sources.size(), options.threads, progress, [&](size_t i) {
    const FeatureSet f = load(i);
    if (f.size() && f.dim() != basis.input_dim())
      throw FileError(sources[i].path, "descriptors have " + std::to_string(f.dim()) +
                                           " dimensions, the basis expects " + std::to_string(basis.input_dim()));
    std::vector<int> keep;
    if (options.sampling != "random") {
      // Strongest first; "persistent": features detected again by more overlapping map images
      // first (responses are < 1, so a redetection outweighs any response).
      std::vector<float> x, y, strength;
      for (size_t k = 0; k < f.size(); ++k) {
        x.push_back(f.keypoints[k].x);
        y.push_back(f.keypoints[k].y);
        const int seen = redetections.empty() || k >= redetections[i].size() ? 0 : redetections[i][k];
        strength.push_back(static_cast<float>(seen) + f.keypoints[k].response);
      }
      keep = StrongestSpread(x, y, strength, db.features_per_image);
    } else {
      keep = SampleIndices(static_cast<int>(f.size()), db.features_per_image, ItemSeed(options.seed, i));
    }
    cv::Mat picked(static_cast<int>(keep.size()), basis.input_dim(), CV_32F);
    PerImage& out = per_image[i];
    const Sim2& m = sources[i].map_from_frame;
    for (size_t r = 0; r < keep.size(); ++r) {
      const Keypoint& k = f.keypoints[keep[r]];
      f.descriptors.row(keep[r]).copyTo(picked.row(static_cast<int>(r)));
      const Eigen::Vector2d p = m * Eigen::Vector2d(k.x, k.y);
      DatabaseFeature d;
      d.x = static_cast<float>(p.x());
      d.y = static_cast<float>(p.y());
      d.angle = static_cast<float>(WrapAngle(m.theta + k.angle));
      d.scale = static_cast<float>(m.scale * k.scale);
      d.image = static_cast<uint32_t>(i);
      out.features.push_back(d);
      out.frame_poses.push_back({k.x, k.y, k.angle, k.scale});
    }
    out.descriptors = db.basis.Project(picked, options.dims);
  });

  std::vector<DatabaseFeature> all;
  std::vector<FramePose> all_frame_poses;
  cv::Mat all_desc(0, options.dims, CV_32F);
  for (size_t i = 0; i < sources.size(); ++i) {
    db.images.push_back({sources[i].path, sources[i].map_from_frame});
    all.insert(all.end(), per_image[i].features.begin(), per_image[i].features.end());
    all_frame_poses.insert(all_frame_poses.end(), per_image[i].frame_poses.begin(), per_image[i].frame_poses.end());
    if (per_image[i].descriptors.rows) all_desc.push_back(per_image[i].descriptors);
  }
  // The stored (quantized) poses are what the database holds in memory too, and what its
  // scale groups are cut on.
  const MapDatabase::PoseCodes codes = EncodePoses(all_frame_poses);
  for (size_t r = 0; r < all.size(); ++r) all[r] = DecodePose(codes, r, db.images[all[r].image], all[r].image);
  // Scale groups cut at quantiles (paper: 10 buckets), so every group holds as many features.
  std::vector<float> scales;
  for (const DatabaseFeature& f : all) scales.push_back(f.scale);
  std::sort(scales.begin(), scales.end());
  const int groups = std::max(1, std::min<int>(options.scale_groups, static_cast<int>(scales.size())));
  for (int g = 1; g < groups; ++g) db.group_cuts.push_back(scales[static_cast<size_t>(g) * scales.size() / groups]);
  std::vector<int> order(all.size());
  std::iota(order.begin(), order.end(), 0);
  std::vector<int> group(all.size());
  for (size_t i = 0; i < all.size(); ++i) group[i] = db.GroupOfScale(all[i].scale);
  // Stable: within a group features stay ordered by image (the file implies the image index).
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return group[a] < group[b]; });
  db.group_begin.assign(groups + 1, 0);
  for (int g : group) ++db.group_begin[g + 1];
  for (int g = 0; g < groups; ++g) db.group_begin[g + 1] += db.group_begin[g];
  db.descriptors = cv::Mat(static_cast<int>(all.size()), options.dims, CV_32F);
  db.pose_codes = codes;
  for (size_t r = 0; r < order.size(); ++r) {
    const int k = order[r];
    db.features.push_back(all[k]);
    all_desc.row(k).copyTo(db.descriptors.row(static_cast<int>(r)));
    db.pose_codes.x[r] = codes.x[k];
    db.pose_codes.y[r] = codes.y[k];
    db.pose_codes.angle[r] = codes.angle[k];
    db.pose_codes.scale[r] = codes.scale[k];
  }
  if (db.encoding == DescriptorEncoding::kUint8) {
    // Per-dimension affine 8-bit code over the stored range; the in-memory copy is the decoded
    // one, so a freshly built database answers exactly as the file it writes.
    db.quant_offset.assign(db.dims, 0.0f);
    db.quant_step.assign(db.dims, 1.0f);
    for (int d = 0; d < db.dims && db.descriptors.rows; ++d) {
      double lo, hi;
      cv::minMaxLoc(db.descriptors.col(d), &lo, &hi);
      db.quant_offset[d] = static_cast<float>(lo);
      db.quant_step[d] = hi > lo ? static_cast<float>((hi - lo) / 255.0) : 1.0f;
    }
    for (int r = 0; r < db.descriptors.rows; ++r) {
      float* row = db.descriptors.ptr<float>(r);
      for (int d = 0; d < db.dims; ++d) {
        const float q = std::round((row[d] - db.quant_offset[d]) / db.quant_step[d]);
        row[d] = db.quant_offset[d] + db.quant_step[d] * std::min(255.0f, std::max(0.0f, q));
      }
    }
  }
  return db;
}

void WriteMapDatabase(const std::string& path, const MapDatabase& db) {
  ByteWriter w;
  const uint32_t n = static_cast<uint32_t>(db.features.size());
  CV_Assert(db.descriptors.rows == static_cast<int>(n) && (n == 0 || db.descriptors.cols == db.dims));
  CV_Assert(static_cast<int>(db.group_cuts.size()) + 1 == db.num_groups());
  w.Put<uint32_t>(static_cast<uint32_t>(db.dims));
  w.Put<uint32_t>(static_cast<uint32_t>(db.encoding));
  w.Put<uint32_t>(static_cast<uint32_t>(db.images.size()));
  w.Put<uint32_t>(n);
  w.Put<uint32_t>(static_cast<uint32_t>(db.num_groups()));
  w.Put<uint32_t>(static_cast<uint32_t>(db.features_per_image));
  w.Put<uint64_t>(db.seed);
  w.Put<int32_t>(db.frame_width);
  w.Put<int32_t>(db.frame_height);
  w.Put<double>(db.mm_per_px);
  w.Put<uint8_t>(db.geo_anchor ? 1 : 0);
  const GeoAnchor geo = db.geo_anchor.value_or(GeoAnchor());
  w.Put<double>(geo.latitude_deg);
  w.Put<double>(geo.longitude_deg);
  w.Put<double>(geo.height_m);
  w.Put<double>(geo.azimuth_deg);
  w.PutString(db.name);
  w.PutString(db.texture);
  w.PutString(db.source);
  w.Put<uint8_t>(db.sift ? 1 : 0);
  const SiftOptions sift = db.sift.value_or(SiftOptions());
  w.Put<double>(sift.downscale);
  w.Put<int32_t>(sift.max_features);
  w.Put<int32_t>(sift.octave_layers);
  for (double v : {sift.contrast_threshold, sift.min_features_per_mpx, sift.adaptive_fill, sift.min_contrast_threshold,
                   sift.edge_threshold, sift.sigma})
    w.Put<double>(v);
  w.Put<int32_t>(sift.keypoint_grid);
  w.Put<int32_t>(sift.first_octave);
  w.Put<int32_t>(sift.octaves);
  const uint32_t d = static_cast<uint32_t>(db.basis.input_dim());
  CV_Assert(db.basis.max_dims() == db.dims);
  w.Put<uint32_t>(d);
  w.PutBytes(db.basis.mean.ptr<float>(), d * sizeof(float));
  for (int r = 0; r < db.dims; ++r) w.PutBytes(db.basis.components.ptr<float>(r), d * sizeof(float));
  w.PutBytes(db.group_cuts.data(), db.group_cuts.size() * sizeof(float));
  w.PutBytes(db.group_begin.data(), db.group_begin.size() * sizeof(uint32_t));
  for (const DatabaseImage& im : db.images) {
    w.PutString(im.path);
    w.Put<double>(im.map_from_frame.t.x());
    w.Put<double>(im.map_from_frame.t.y());
    w.Put<double>(im.map_from_frame.theta);
    w.Put<double>(im.map_from_frame.scale);
  }
  // Compact poses: the feature counts of each image in each group (features within a group
  // ordered by image), the quantization, the codes.
  const int groups = db.num_groups();
  std::vector<uint16_t> counts(static_cast<size_t>(groups) * db.images.size(), 0);
  for (int g = 0; g < groups; ++g) {
    for (uint32_t i = db.group_begin[g]; i < db.group_begin[g + 1]; ++i) {
      const DatabaseFeature& f = db.features[i];
      if (f.image >= db.images.size() || (i > db.group_begin[g] && f.image < db.features[i - 1].image))
        throw FileError(path, "cannot write: the features of a scale group must be ordered by image");
      uint16_t& c = counts[static_cast<size_t>(g) * db.images.size() + f.image];
      if (c == 65535) throw FileError(path, "cannot write: more than 65535 features of one image in one scale group");
      ++c;
    }
  }
  // The codes held are written as they are (features are their decoding); a database built in
  // code from map poses is quantized here.
  const bool codes_held = db.pose_codes.x.size() == n && db.pose_codes.y.size() == n &&
                          db.pose_codes.angle.size() == n && db.pose_codes.scale.size() == n;
  MapDatabase::PoseCodes derived;
  const MapDatabase::PoseCodes* codes = &db.pose_codes;
  if (!codes_held) {
    std::vector<FramePose> poses;
    for (const DatabaseFeature& f : db.features) {
      const Sim2& m = db.images[f.image].map_from_frame;
      const Eigen::Vector2d q = m.Inverse() * Eigen::Vector2d(f.x, f.y);
      if (!(f.scale > 0)) throw FileError(path, "cannot write: a feature scale is not positive");
      poses.push_back({q.x(), q.y(), f.angle - m.theta, f.scale / m.scale});
    }
    derived = EncodePoses(poses);
    codes = &derived;
  }
  for (double v : {codes->origin_x, codes->origin_y, codes->step_px, codes->log_scale_origin, codes->log_scale_step})
    w.Put<double>(v);
  w.PutBytes(counts.data(), counts.size() * sizeof(uint16_t));
  for (uint32_t i = 0; i < n; ++i) {
    w.Put<uint16_t>(codes->x[i]);
    w.Put<uint16_t>(codes->y[i]);
    w.Put<uint16_t>(codes->angle[i]);
    w.Put<uint8_t>(codes->scale[i]);
  }
  CV_Assert(db.repeated.empty() || db.repeated.size() == n);
  // Repeat flags: checked or not, then one bit per feature (bit i % 8 of byte i / 8).
  w.Put<uint8_t>(db.repeated.empty() ? 0 : 1);
  if (!db.repeated.empty()) {
    std::vector<uint8_t> bits((n + 7) / 8, 0);
    for (uint32_t i = 0; i < n; ++i)
      if (db.repeated[i]) bits[i / 8] |= static_cast<uint8_t>(1u << (i % 8));
    w.PutBytes(bits.data(), bits.size());
  }
  if (db.encoding == DescriptorEncoding::kUint8) {
    CV_Assert(static_cast<int>(db.quant_offset.size()) == db.dims);
    w.PutBytes(db.quant_offset.data(), db.dims * sizeof(float));
    w.PutBytes(db.quant_step.data(), db.dims * sizeof(float));
    std::vector<uint8_t> q(db.dims);
    for (uint32_t r = 0; r < n; ++r) {
      const float* row = db.descriptors.ptr<float>(static_cast<int>(r));
      for (int k = 0; k < db.dims; ++k) {
        const float v = std::round((row[k] - db.quant_offset[k]) / db.quant_step[k]);
        q[k] = static_cast<uint8_t>(std::min(255.0f, std::max(0.0f, v)));
      }
      w.PutBytes(q.data(), q.size());
    }
  } else {
    for (uint32_t r = 0; r < n; ++r)
      w.PutBytes(db.descriptors.ptr<float>(static_cast<int>(r)), db.dims * sizeof(float));
  }
  WriteBinaryFile(path, kDbMagic, kDbVersion, w.bytes());
}

MapDatabase ReadMapDatabase(const std::string& path) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kDbMagic, kDbOldestVersion, kDbVersion, &version);
  ByteReader r(path, payload.data(), payload.size());
  MapDatabase db;
  db.dims = static_cast<int>(r.Get<uint32_t>());
  const uint32_t encoding = r.Get<uint32_t>();
  const uint32_t num_images = r.Get<uint32_t>();
  const uint32_t n = r.Get<uint32_t>();
  const uint32_t groups = r.Get<uint32_t>();
  db.features_per_image = static_cast<int>(r.Get<uint32_t>());
  db.seed = r.Get<uint64_t>();
  if (db.dims < 1 || db.dims > 128) throw FileError(path, "bad descriptor dimension " + std::to_string(db.dims));
  if (encoding > 1) throw FileError(path, "unknown descriptor encoding " + std::to_string(encoding));
  db.encoding = static_cast<DescriptorEncoding>(encoding);
  if (groups < 1 || groups > 1000) throw FileError(path, "bad scale group count " + std::to_string(groups));
  // Each feature needs >= 8 bytes and each image >= 36: reject absurd counts before allocating.
  if (n > r.remaining() / 8 || num_images > r.remaining() / 36)
    throw FileError(path, "feature or image count does not fit the file (truncated or corrupt)");
  db.frame_width = r.Get<int32_t>();
  db.frame_height = r.Get<int32_t>();
  db.mm_per_px = r.Get<double>();
  if (!(db.mm_per_px > 0 && db.mm_per_px < 1e6)) throw FileError(path, "bad mm_per_px");
  if (db.frame_width < 0 || db.frame_height < 0 || db.frame_width > 1000000 || db.frame_height > 1000000)
    throw FileError(path, "bad frame size " + std::to_string(db.frame_width) + " x " + std::to_string(db.frame_height));
  const uint8_t has_geo = r.Get<uint8_t>();
  GeoAnchor geo;
  geo.latitude_deg = r.Get<double>();
  geo.longitude_deg = r.Get<double>();
  geo.height_m = r.Get<double>();
  geo.azimuth_deg = r.Get<double>();
  if (has_geo > 1) throw FileError(path, "bad geo anchor flag " + std::to_string(has_geo));
  if (has_geo) {
    const std::string problem = GeoAnchorProblem(geo);
    if (!problem.empty()) throw FileError(path, "geo anchor " + problem);
    db.geo_anchor = geo;
  }
  db.name = r.GetString();
  db.texture = r.GetString();
  db.source = r.GetString();
  if (version >= 2) {
    const uint8_t has_sift = r.Get<uint8_t>();
    SiftOptions s;
    s.downscale = r.Get<double>();
    s.max_features = r.Get<int32_t>();
    s.octave_layers = r.Get<int32_t>();
    for (double* v : {&s.contrast_threshold, &s.min_features_per_mpx, &s.adaptive_fill, &s.min_contrast_threshold,
                      &s.edge_threshold, &s.sigma})
      *v = r.Get<double>();
    if (version >= 4) s.keypoint_grid = r.Get<int32_t>();
    if (version >= 6) {
      s.first_octave = r.Get<int32_t>();
      s.octaves = r.Get<int32_t>();
    }
    if (has_sift > 1) throw FileError(path, "bad SIFT settings flag");
    if (has_sift) {
      if (!std::isfinite(s.downscale) || !std::isfinite(s.contrast_threshold) || !s.Check())
        throw FileError(path, "invalid SIFT settings");
      db.sift = s;
    }
  }
  const uint32_t d = r.Get<uint32_t>();
  if (d < static_cast<uint32_t>(db.dims) || d > 4096) throw FileError(path, "bad basis input dimension " + std::to_string(d));
  db.basis.mean = cv::Mat(1, static_cast<int>(d), CV_32F);
  r.GetBytes(db.basis.mean.ptr<float>(), d * sizeof(float));
  db.basis.components = cv::Mat(db.dims, static_cast<int>(d), CV_32F);
  r.GetBytes(db.basis.components.ptr<float>(), size_t(db.dims) * d * sizeof(float));
  CheckValues(path, db.basis.mean.ptr<float>(), d, kMaxDescriptorValue, "basis mean");
  CheckValues(path, db.basis.components.ptr<float>(), size_t(db.dims) * d, kMaxDescriptorValue, "basis component");
  db.basis.eigenvalues.assign(db.dims, 0.0f);
  db.group_cuts.resize(groups - 1);
  r.GetBytes(db.group_cuts.data(), db.group_cuts.size() * sizeof(float));
  db.group_begin.resize(groups + 1);
  r.GetBytes(db.group_begin.data(), db.group_begin.size() * sizeof(uint32_t));
  for (float c : db.group_cuts)
    if (!std::isfinite(c)) throw FileError(path, "inconsistent scale groups: non-finite group cut");
  if (db.group_begin.front() != 0 || db.group_begin.back() != n ||
      !std::is_sorted(db.group_begin.begin(), db.group_begin.end()) ||
      !std::is_sorted(db.group_cuts.begin(), db.group_cuts.end()))
    throw FileError(path, "inconsistent scale groups");
  db.images.resize(num_images);
  for (DatabaseImage& im : db.images) {
    im.path = r.GetString();
    const double x = r.Get<double>(), y = r.Get<double>(), theta = r.Get<double>(), s = r.Get<double>();
    const size_t at = &im - db.images.data();
    if (!FiniteWithin(x, kMaxCoordinatePx) || !FiniteWithin(y, kMaxCoordinatePx) || !std::isfinite(theta))
      throw FileError(path, "image " + std::to_string(at) + " has a non-finite pose or one beyond " +
                                std::to_string(static_cast<long long>(kMaxCoordinatePx)) + " px");
    if (!(s > 0 && s <= kMaxImageScale))
      throw FileError(path, "image " + std::to_string(at) + " has scale " + std::to_string(s) + " outside (0, 100]");
    im.map_from_frame = Sim2(s, theta, Eigen::Vector2d(x, y));
  }
  db.features.resize(n);
  if (version >= 5) {
    MapDatabase::PoseCodes& c = db.pose_codes;
    for (double* v : {&c.origin_x, &c.origin_y, &c.step_px, &c.log_scale_origin, &c.log_scale_step}) *v = r.Get<double>();
    if (!FiniteWithin(c.origin_x, kMaxCoordinatePx) || !FiniteWithin(c.origin_y, kMaxCoordinatePx) ||
        !(c.step_px > 0 && c.step_px * 65535 <= 2 * kMaxCoordinatePx) || !FiniteWithin(c.log_scale_origin, 20) ||
        !(c.log_scale_step > 0 && c.log_scale_origin + c.log_scale_step * 255 <= 20))
      throw FileError(path, "bad feature pose quantization");
    if (size_t(groups) * num_images > r.remaining() / 2) throw FileError(path, "feature count table does not fit the file");
    std::vector<uint16_t> counts(size_t(groups) * num_images);
    r.GetBytes(counts.data(), counts.size() * sizeof(uint16_t));
    std::vector<uint32_t> image_of(n);
    for (uint32_t g = 0; g < groups; ++g) {
      uint32_t at = db.group_begin[g];
      for (uint32_t i = 0; i < num_images; ++i) {
        const uint32_t k = counts[size_t(g) * num_images + i];
        if (k > db.group_begin[g + 1] - at)
          throw FileError(path, "feature counts of scale group " + std::to_string(g) + " exceed its size");
        std::fill(image_of.begin() + at, image_of.begin() + at + k, i);
        at += k;
      }
      if (at != db.group_begin[g + 1])
        throw FileError(path, "feature counts of scale group " + std::to_string(g) + " do not add up to its size");
    }
    if (n > r.remaining() / 7) throw FileError(path, "feature block does not fit the file (truncated or corrupt)");
    c.x.resize(n), c.y.resize(n), c.angle.resize(n), c.scale.resize(n);
    for (uint32_t i = 0; i < n; ++i) {
      c.x[i] = r.Get<uint16_t>();
      c.y[i] = r.Get<uint16_t>();
      c.angle[i] = r.Get<uint16_t>();
      c.scale[i] = r.Get<uint8_t>();
      db.features[i] = DecodePose(c, i, db.images[image_of[i]], image_of[i]);
    }
  }
  for (DatabaseFeature& f : db.features) {
    if (version < 5) {
      f.x = r.Get<float>();
      f.y = r.Get<float>();
      f.angle = r.Get<float>();
      f.scale = r.Get<float>();
      f.image = r.Get<uint32_t>();
    }
    if (f.image >= num_images) throw FileError(path, "feature refers to image " + std::to_string(f.image) +
                                                         " of " + std::to_string(num_images));
    const size_t at = &f - db.features.data();
    if (!FiniteWithin(f.x, kMaxCoordinatePx) || !FiniteWithin(f.y, kMaxCoordinatePx) || !std::isfinite(f.angle))
      throw FileError(path, "feature " + std::to_string(at) + " has a non-finite pose or one beyond " +
                                std::to_string(static_cast<long long>(kMaxCoordinatePx)) + " px");
    if (!(f.scale > 0 && std::isfinite(f.scale)))
      throw FileError(path, "feature " + std::to_string(at) + " has scale " + std::to_string(f.scale) + " (must be > 0)");
  }
  if (version >= 3) {
    const uint8_t checked = r.Get<uint8_t>();
    if (checked > 1) throw FileError(path, "bad repeat-check flag " + std::to_string(checked));
    if (checked) {
      std::vector<uint8_t> bits((n + 7) / 8, 0);
      r.GetBytes(bits.data(), bits.size());
      db.repeated.assign(n, 0);
      for (uint32_t i = 0; i < n; ++i) db.repeated[i] = (bits[i / 8] >> (i % 8)) & 1u;
      if (n % 8 && (bits.back() >> (n % 8)))
        throw FileError(path, "repeat flags set beyond the last feature");
    }
  }
  db.descriptors = cv::Mat(static_cast<int>(n), db.dims, CV_32F);
  if (db.encoding == DescriptorEncoding::kUint8) {
    db.quant_offset.resize(db.dims);
    db.quant_step.resize(db.dims);
    r.GetBytes(db.quant_offset.data(), db.dims * sizeof(float));
    r.GetBytes(db.quant_step.data(), db.dims * sizeof(float));
    CheckValues(path, db.quant_offset.data(), db.dims, kMaxDescriptorValue, "quantization offset");
    CheckValues(path, db.quant_step.data(), db.dims, kMaxDescriptorValue, "quantization step");
    for (int k = 0; k < db.dims; ++k)
      if (!(db.quant_step[k] > 0))
        throw FileError(path, "quantization step " + std::to_string(k) + " is not positive");
    if (r.remaining() != size_t(n) * db.dims) throw FileError(path, "descriptor block has the wrong size");
    std::vector<uint8_t> q(db.dims);
    for (uint32_t i = 0; i < n; ++i) {
      r.GetBytes(q.data(), q.size());
      float* row = db.descriptors.ptr<float>(static_cast<int>(i));
      for (int k = 0; k < db.dims; ++k) row[k] = db.quant_offset[k] + db.quant_step[k] * q[k];
    }
  } else {
    if (r.remaining() != size_t(n) * db.dims * sizeof(float))
      throw FileError(path, "descriptor block has the wrong size");
    if (n) r.GetBytes(db.descriptors.ptr<float>(), size_t(n) * db.dims * sizeof(float));
    if (n) CheckValues(path, db.descriptors.ptr<float>(), size_t(n) * db.dims, kMaxDescriptorValue, "descriptor");
  }
  return db;
}


}  // namespace mgps
