#include "stitching/mosaic_parts.h"

#include <cstring>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "mapping/frame_chunks.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

constexpr char kPartMagic[8] = {'M', 'G', 'P', 'S', 'M', 'P', 'R', 'T'};
constexpr uint32_t kPartVersion = 1;
constexpr char kPhotometryMagic[8] = {'M', 'G', 'P', 'S', 'P', 'H', 'O', 'T'};
constexpr uint32_t kPhotometryVersion = 1;
// Bytes of one index entry: int32 level, col, row, uint64 offset, uint32 bytes, uint64 checksum.
constexpr uint64_t kEntryBytes = 3 * 4 + 8 + 4 + 8;
// The trailer: uint64 index offset, the magic.
constexpr uint64_t kTrailerBytes = 8 + 8;

std::string HeaderBytes(const MosaicPartHeader& h) {
  ByteWriter w;
  w.PutBytes(kPartMagic, 8);
  w.Put<uint32_t>(kPartVersion);
  w.Put<uint32_t>(0);
  w.PutString(h.settings);
  for (int v : {h.chunks, h.chunk, h.width, h.height, h.tile, h.levels}) w.Put<int32_t>(v);
  return w.bytes();
}

}  // namespace

void WritePhotometryFile(const std::string& path, const Photometry& p, const std::string& settings) {
  ByteWriter w;
  w.PutString(settings);
  const bool flat = !p.flat.empty();
  w.Put<int32_t>(flat ? p.flat.rows : 0);
  w.Put<int32_t>(flat ? p.flat.cols : 0);
  if (flat) {
    const cv::Mat f = p.flat.isContinuous() ? p.flat : p.flat.clone();
    if (f.type() != CV_32F) throw UsageError("mosaic: the flat field is not CV_32F");
    w.PutBytes(f.data, f.total() * sizeof(float));
  }
  w.Put<uint32_t>(static_cast<uint32_t>(p.gain.size()));
  for (double g : p.gain) w.Put<double>(g);
  w.Put<double>(p.corner_ratio);
  w.Put<uint64_t>(p.pairs);
  w.Put<double>(p.overlap_rms_before);
  w.Put<double>(p.overlap_rms_after);
  WriteBinaryFile(path, kPhotometryMagic, kPhotometryVersion, w.bytes());
}

Photometry ReadPhotometryFile(const std::string& path, std::string* settings) {
  if (!fs::exists(path)) throw FileError(path, "no such file");
  const std::string payload = ReadBinaryFile(path, kPhotometryMagic, kPhotometryVersion, kPhotometryVersion);
  ByteReader r(path, payload.data(), payload.size());
  Photometry p;
  const std::string text = r.GetString();
  if (settings) *settings = text;
  const int rows = r.Get<int32_t>(), cols = r.Get<int32_t>();
  if (rows < 0 || cols < 0 || (rows == 0) != (cols == 0) || uint64_t(rows) * uint64_t(cols) * 4 > r.remaining())
    throw FileError(path, "flat field of " + std::to_string(rows) + "x" + std::to_string(cols) + " does not fit the file");
  if (rows > 0) {
    p.flat = cv::Mat(rows, cols, CV_32F);
    r.GetBytes(p.flat.data, p.flat.total() * sizeof(float));
  }
  const uint32_t gains = r.Get<uint32_t>();
  if (uint64_t(gains) * 8 > r.remaining()) throw FileError(path, std::to_string(gains) + " gains do not fit the file");
  p.gain.resize(gains);
  for (double& g : p.gain) g = r.Get<double>();
  p.corner_ratio = r.Get<double>();
  p.pairs = r.Get<uint64_t>();
  p.overlap_rms_before = r.Get<double>();
  p.overlap_rms_after = r.Get<double>();
  if (r.remaining() != 0) throw FileError(path, std::to_string(r.remaining()) + " bytes after the data");
  return p;
}

std::pair<int, int> TileRowsOfPart(int rows, int chunks, int chunk, int level) {
  const FrameChunk c = ChunkOfFrames(static_cast<size_t>(rows), chunks, (chunk + level) % chunks);
  return {static_cast<int>(c.begin), static_cast<int>(c.end)};
}

MosaicPartWriter::MosaicPartWriter(const std::string& path, const MosaicPartHeader& header)
    : path_(path), file_(path) {
  out_.open(file_.temp_path(), std::ios::binary | std::ios::trunc);
  if (!out_) throw FileError(path, "cannot open for writing");
  const std::string bytes = HeaderBytes(header);
  out_.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  at_ = bytes.size();
}

MosaicPartWriter::~MosaicPartWriter() = default;

void MosaicPartWriter::Add(int level, int col, int row, const cv::Mat& tile) {
  std::vector<uchar> png;
  if (!cv::imencode(".png", tile, png)) throw FileError(path_, "cannot encode a tile as PNG");
  out_.write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  if (!out_) throw FileError(path_, "cannot write a tile (disk full?)");
  index_.push_back({level, col, row, at_, static_cast<uint32_t>(png.size()), Fnv1a64(png.data(), png.size())});
  at_ += png.size();
}

void MosaicPartWriter::Commit() {
  ByteWriter w;
  w.Put<uint32_t>(static_cast<uint32_t>(index_.size()));
  for (const Entry& e : index_) {
    w.Put<int32_t>(e.level);
    w.Put<int32_t>(e.col);
    w.Put<int32_t>(e.row);
    w.Put<uint64_t>(e.offset);
    w.Put<uint32_t>(e.bytes);
    w.Put<uint64_t>(e.checksum);
  }
  w.Put<uint64_t>(at_);
  w.PutBytes(kPartMagic, 8);
  out_.write(w.bytes().data(), static_cast<std::streamsize>(w.bytes().size()));
  out_.close();
  if (!out_) throw FileError(path_, "cannot finish the file (disk full?)");
  file_.Commit();
}

MosaicPartReader::MosaicPartReader(const std::string& path) : path_(path) {
  std::error_code ec;
  const uintmax_t size = fs::file_size(path, ec);
  if (ec) throw FileError(path, "no such file");
  in_.open(path, std::ios::binary);
  if (!in_) throw FileError(path, "cannot open");
  auto read = [&](uint64_t offset, uint64_t bytes) {
    if (offset + bytes > size) throw FileError(path, "truncated: needs " + std::to_string(offset + bytes) +
                                                         " bytes, the file has " + std::to_string(size));
    std::string out(bytes, '\0');
    in_.seekg(static_cast<std::streamoff>(offset));
    in_.read(out.data(), static_cast<std::streamsize>(bytes));
    if (!in_) throw FileError(path, "cannot read");
    return out;
  };
  // The fixed start: magic, version, flags, settings length.
  const std::string start = read(0, 20);
  if (std::memcmp(start.data(), kPartMagic, 8) != 0) throw FileError(path, "not an mgps mosaic part (magic)");
  uint32_t version = 0, flags = 0, n_settings = 0;
  std::memcpy(&version, start.data() + 8, 4);
  std::memcpy(&flags, start.data() + 12, 4);
  std::memcpy(&n_settings, start.data() + 16, 4);
  if (version != kPartVersion)
    throw FileError(path, "mosaic part version " + std::to_string(version) + ", this mgps reads " +
                              std::to_string(kPartVersion));
  if (flags != 0) throw FileError(path, "unknown flags " + std::to_string(flags));
  const std::string rest = read(20, uint64_t(n_settings) + 24);
  header_.settings = rest.substr(0, n_settings);
  int32_t v[6];
  std::memcpy(v, rest.data() + n_settings, sizeof(v));
  header_.chunks = v[0], header_.chunk = v[1], header_.width = v[2], header_.height = v[3];
  header_.tile = v[4], header_.levels = v[5];
  const uint64_t body = 20 + uint64_t(n_settings) + 24;
  if (size < body + 4 + kTrailerBytes) throw FileError(path, "truncated: no index");
  const std::string trailer = read(size - kTrailerBytes, kTrailerBytes);
  if (std::memcmp(trailer.data() + 8, kPartMagic, 8) != 0)
    throw FileError(path, "truncated or damaged: no end mark (a part that was not finished?)");
  uint64_t index_at = 0;
  std::memcpy(&index_at, trailer.data(), 8);
  if (index_at < body || index_at + 4 + kTrailerBytes > size) throw FileError(path, "damaged: index offset out of range");
  uint32_t n = 0;
  std::memcpy(&n, read(index_at, 4).data(), 4);
  if (index_at + 4 + uint64_t(n) * kEntryBytes + kTrailerBytes != size)
    throw FileError(path, "size " + std::to_string(size) + " bytes does not match its index of " + std::to_string(n) +
                              " tiles");
  const std::string index = read(index_at + 4, uint64_t(n) * kEntryBytes);
  ByteReader r(path, index.data(), index.size());
  for (uint32_t k = 0; k < n; ++k) {
    const int level = r.Get<int32_t>(), col = r.Get<int32_t>(), row = r.Get<int32_t>();
    Entry e;
    e.offset = r.Get<uint64_t>();
    e.bytes = r.Get<uint32_t>();
    e.checksum = r.Get<uint64_t>();
    if (e.offset < body || e.offset + e.bytes > index_at) throw FileError(path, "damaged: a tile lies outside the file's tiles");
    if (!index_.emplace(std::make_tuple(level, col, row), e).second)
      throw FileError(path, "damaged: tile " + std::to_string(col) + "," + std::to_string(row) + " of level " +
                                std::to_string(level) + " listed twice");
  }
}

cv::Mat MosaicPartReader::Tile(int level, int col, int row) const {
  auto it = index_.find({level, col, row});
  const std::string where = "tile " + std::to_string(col) + "," + std::to_string(row) + " of level " + std::to_string(level);
  if (it == index_.end()) throw FileError(path_, "lacks " + where);
  std::vector<uchar> png(it->second.bytes);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(it->second.offset));
    in_.read(reinterpret_cast<char*>(png.data()), static_cast<std::streamsize>(png.size()));
    if (!in_) throw FileError(path_, "cannot read " + where);
  }
  if (Fnv1a64(png.data(), png.size()) != it->second.checksum) throw FileError(path_, where + ": checksum mismatch (damaged)");
  cv::Mat tile = cv::imdecode(png, cv::IMREAD_UNCHANGED);
  if (tile.empty() || tile.type() != CV_8U || tile.rows != header_.tile || tile.cols != header_.tile)
    throw FileError(path_, where + ": not a " + std::to_string(header_.tile) + "x" + std::to_string(header_.tile) +
                               " 8-bit image");
  return tile;
}

}  // namespace mgps
