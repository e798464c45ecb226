// The files of a mosaic rendered as a job array (`mgps mosaic --chunks K --chunk k`, then
// `--merge`; docs/scale.md): part k of K holds a band of every level's rows of TIFF tiles
// (TileRowsOfPart),
// and the parts share one photometric compensation (photometry.h), estimated once.
//
// Part file WORK/mosaic/parts/tiles-<k>-of-<K>.tiles (little endian), written as it is rendered
// so that a part never sits whole in memory:
//   char magic[8] "MGPSMPRT", uint32 version 1, uint32 flags 0,
//   uint32 n_settings, n_settings bytes (the settings text the part was made with),
//   int32 chunks, chunk, width, height, tile, levels   (the mosaic's level-0 size, px)
//   the tiles' PNG images (tile x tile, 8-bit gray; the edge tiles padded with 0 as in the TIFF),
//   the index: uint32 n, n x {int32 level, col, row, uint64 offset, uint32 bytes, uint64 fnv1a64},
//   uint64 index offset, char magic[8] "MGPSMPRT".
// A reader checks both magics, the version, the flags, that the file's size is the one the
// index implies, that every tile lies between the header and the index, and a tile's checksum
// when it is read.
//
// Photometry file WORK/mosaic/parts/photometry.bin: the common binary container (core/binary_io.h,
// magic "MGPSPHOT", version 1) holding uint32 n_settings + settings text, int32 rows, cols of the
// flat field (0 0: none) and rows x cols float32, uint32 n_gains + n_gains float64, float64
// corner_ratio, uint64 pairs, float64 overlap_rms_before, overlap_rms_after.
#pragma once

#include <cstdint>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>
#include <vector>

#include <opencv2/core.hpp>

#include "core/binary_io.h"
#include "stitching/photometry.h"

namespace mgps {

// Writes `photometry` with the settings text it was estimated with (atomically).
void WritePhotometryFile(const std::string& path, const Photometry& photometry, const std::string& settings);
// Reads it back; *settings gets the text. Throws FileError for a missing, foreign or damaged file.
Photometry ReadPhotometryFile(const std::string& path, std::string* settings);

// What a part file says about itself.
struct MosaicPartHeader {
  std::string settings;
  int chunks = 0;
  int chunk = 0;
  int width = 0;
  int height = 0;
  int tile = 0;
  int levels = 0;
};

// Rows [begin, end) of level `level`'s `rows` rows of tiles that part `chunk` of `chunks`
// renders: band (chunk + level) mod chunks of the split of frames into chunks (ChunkOfFrames).
// The rotation by level spreads the reduced levels, which have fewer rows than there are parts,
// over the parts (unrotated, the last part would hold a row of every one of them).
std::pair<int, int> TileRowsOfPart(int rows, int chunks, int chunk, int level);

// Streams the tiles of a part into its file (a temporary, renamed into place by Commit).
class MosaicPartWriter {
 public:
  MosaicPartWriter(const std::string& path, const MosaicPartHeader& header);
  ~MosaicPartWriter();
  // A tile x tile CV_8U tile; any order, each (level, col, row) once.
  void Add(int level, int col, int row, const cv::Mat& tile);
  void Commit();

 private:
  struct Entry {
    int level, col, row;
    uint64_t offset;
    uint32_t bytes;
    uint64_t checksum;
  };
  std::string path_;
  AtomicFile file_;
  std::ofstream out_;
  uint64_t at_ = 0;
  std::vector<Entry> index_;
};

// Reads tiles of a part file. Thread-safe.
class MosaicPartReader {
 public:
  // Opens and checks the file (FileError naming it when it is not a whole part file).
  explicit MosaicPartReader(const std::string& path);
  const MosaicPartHeader& header() const { return header_; }
  const std::string& path() const { return path_; }
  // Tiles held.
  size_t size() const { return index_.size(); }
  bool Has(int level, int col, int row) const { return index_.count({level, col, row}) > 0; }
  // The tile (tile x tile CV_8U); FileError when the part lacks it or it is damaged.
  cv::Mat Tile(int level, int col, int row) const;

 private:
  struct Entry {
    uint64_t offset;
    uint32_t bytes;
    uint64_t checksum;
  };
  std::string path_;
  MosaicPartHeader header_;
  std::map<std::tuple<int, int, int>, Entry> index_;
  mutable std::mutex mutex_;
  mutable std::ifstream in_;
};

}  // namespace mgps
