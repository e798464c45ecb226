// The fast PNG decoder against libpng (cv::imread): the same pixels for every filter, depth and
// colour it takes, false for the PNGs it leaves to OpenCV and for corrupt files, never a crash.
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <libdeflate.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/image_io.h"
#include "core/png_reader.h"
#include "tests/test_util.h"

namespace mgps {
namespace {

using PngReader = ::mgps::testing::TempDirTest;

void PutBigEndian32(std::string* s, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) s->push_back(static_cast<char>((v >> shift) & 0xff));
}

void AppendChunk(std::string* png, const char type[4], const std::string& body) {
  PutBigEndian32(png, static_cast<uint32_t>(body.size()));
  const std::string typed = std::string(type, 4) + body;
  png->append(typed);
  PutBigEndian32(png, libdeflate_crc32(0, typed.data(), typed.size()));
}

int Paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return pa <= pb && pa <= pc ? a : (pb <= pc ? b : c);
}

// A PNG of `rows` (big-endian samples, bpp bytes per pixel) with row y filtered by filters[y %
// size], written by this test rather than libpng so that every filter type occurs.
struct PngSpec {
  int width = 0, height = 0, depth = 8, color_type = 0, interlace = 0;
  std::vector<int> filters = {0, 1, 2, 3, 4};
  std::string extra_chunk_type;  // e.g. "tRNS", written before the image data
  int idat_pieces = 3;
};

std::string EncodePng(const PngSpec& spec, const std::vector<uint8_t>& rows) {
  const int channels = spec.color_type == 2 ? 3 : 1;
  const int bpp = std::max(1, channels * spec.depth / 8);
  const size_t row_bytes = (size_t(spec.width) * channels * spec.depth + 7) / 8;
  std::string filtered;
  for (int y = 0; y < spec.height; ++y) {
    const int filter = spec.filters[y % spec.filters.size()];
    filtered.push_back(static_cast<char>(filter));
    const uint8_t* row = rows.data() + y * row_bytes;
    for (size_t x = 0; x < row_bytes; ++x) {
      const int a = x >= size_t(bpp) ? row[x - bpp] : 0;
      const int b = y > 0 ? row[x - row_bytes] : 0;
      const int c = y > 0 && x >= size_t(bpp) ? row[x - row_bytes - bpp] : 0;
      const int predictor[5] = {0, a, b, (a + b) / 2, Paeth(a, b, c)};
      filtered.push_back(static_cast<char>(row[x] - predictor[filter]));
    }
  }
  libdeflate_compressor* compressor = libdeflate_alloc_compressor(6);
  std::string zlib(libdeflate_zlib_compress_bound(compressor, filtered.size()), '\0');
  zlib.resize(libdeflate_zlib_compress(compressor, filtered.data(), filtered.size(), zlib.data(), zlib.size()));
  libdeflate_free_compressor(compressor);

  std::string png = "\x89PNG\r\n\x1a\n";
  std::string ihdr;
  PutBigEndian32(&ihdr, spec.width);
  PutBigEndian32(&ihdr, spec.height);
  ihdr += {static_cast<char>(spec.depth), static_cast<char>(spec.color_type), 0, 0, static_cast<char>(spec.interlace)};
  AppendChunk(&png, "IHDR", ihdr);
  AppendChunk(&png, "tEXt", std::string("Comment\0mgps test", 17));
  if (!spec.extra_chunk_type.empty()) AppendChunk(&png, spec.extra_chunk_type.c_str(), std::string(6, '\0'));
  const size_t piece = zlib.size() / spec.idat_pieces + 1;
  for (size_t start = 0; start < zlib.size(); start += piece) AppendChunk(&png, "IDAT", zlib.substr(start, piece));
  AppendChunk(&png, "IEND", "");
  return png;
}

std::vector<uint8_t> RandomRows(const PngSpec& spec, uint32_t seed) {
  const int channels = spec.color_type == 2 ? 3 : 1;
  std::vector<uint8_t> rows(size_t(spec.height) * ((size_t(spec.width) * channels * spec.depth + 7) / 8));
  std::mt19937 rng(seed);
  // Smooth ramps plus noise, so that every predictor has something to predict.
  for (size_t i = 0; i < rows.size(); ++i) rows[i] = static_cast<uint8_t>(i / 7 + rng() % 23);
  return rows;
}

// What cv::imread makes of the same bytes, as DecodePngFast lays it out (RGB, not BGR).
cv::Mat LibpngDecode(const std::string& path) {
  cv::Mat image = cv::imread(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR);
  if (image.channels() == 3) cv::cvtColor(image, image, cv::COLOR_BGR2RGB);
  return image;
}

void ExpectSamePixels(const cv::Mat& a, const cv::Mat& b, const std::string& what) {
  ASSERT_EQ(a.type(), b.type()) << what;
  ASSERT_EQ(a.size(), b.size()) << what;
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << what;
}

TEST_F(PngReader, EveryFilterDepthAndColourGivesLibpngsPixels) {
  int cases = 0;
  for (const auto& [depth, color_type] : std::vector<std::pair<int, int>>{{8, 0}, {16, 0}, {8, 2}}) {
    for (int width : {1, 2, 15, 16, 17, 33, 250}) {
      for (const std::vector<int>& filters : std::vector<std::vector<int>>{{0, 1, 2, 3, 4}, {1}, {4, 3}, {2, 1, 1}}) {
        PngSpec spec;
        spec.width = width;
        spec.height = 9;
        spec.depth = depth;
        spec.color_type = color_type;
        spec.filters = filters;
        const std::string png = EncodePng(spec, RandomRows(spec, 7 * width + depth));
        const std::string path = Path("case.png");
        WriteFileAtomic(path, png);
        const std::string what = "depth " + std::to_string(depth) + " colour " + std::to_string(color_type) +
                                 " width " + std::to_string(width) + " filter " + std::to_string(filters[0]);
        cv::Mat fast;
        ASSERT_TRUE(DecodePngFast(png, &fast)) << what;
        ExpectSamePixels(fast, LibpngDecode(path), what);
        // ReadGrayImage (which takes this path) against imread and OpenCV's own conversion.
        cv::Mat reference = cv::imread(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR);
        if (reference.channels() == 3) cv::cvtColor(reference, reference, cv::COLOR_BGR2GRAY);
        ExpectSamePixels(ReadGrayImage(path), reference, what + " (ReadGrayImage)");
        ++cases;
      }
    }
  }
  EXPECT_EQ(cases, 3 * 7 * 4);
}

TEST_F(PngReader, OpenCvsOwnPngsAtEveryCompressionGiveTheSamePixels) {
  cv::Mat gray(97, 131, CV_8UC1), deep(40, 77, CV_16UC1), colour(50, 61, CV_8UC3);
  cv::RNG rng(3);
  rng.fill(gray, cv::RNG::UNIFORM, 0, 256);
  rng.fill(deep, cv::RNG::UNIFORM, 0, 65536);
  rng.fill(colour, cv::RNG::UNIFORM, 0, 256);
  for (const cv::Mat* image : {&gray, &deep, &colour}) {
    for (int level : {0, 1, 3, 9}) {
      for (int strategy : {cv::IMWRITE_PNG_STRATEGY_DEFAULT, cv::IMWRITE_PNG_STRATEGY_FILTERED,
                           cv::IMWRITE_PNG_STRATEGY_RLE}) {
        const std::string path = Path("cv.png");
        ASSERT_TRUE(cv::imwrite(path, *image,
                                {cv::IMWRITE_PNG_COMPRESSION, level, cv::IMWRITE_PNG_STRATEGY, strategy}));
        cv::Mat fast;
        ASSERT_TRUE(DecodePngFast(ReadFileBytes(path), &fast)) << level << " " << strategy;
        ExpectSamePixels(fast, LibpngDecode(path), "level " + std::to_string(level));
      }
    }
  }
}

TEST_F(PngReader, LeavesOtherPngsToOpenCv) {
  PngSpec base;
  base.width = 20;
  base.height = 6;
  struct Case {
    std::string what;
    PngSpec spec;
  };
  std::vector<Case> cases;
  PngSpec interlaced = base, palette = base, four_bit = base, transparent = base, sixteen_rgb = base;
  interlaced.interlace = 1;
  palette.color_type = 3;
  four_bit.depth = 4;
  transparent.extra_chunk_type = "tRNS";
  sixteen_rgb.depth = 16;
  sixteen_rgb.color_type = 2;
  for (const auto& [what, spec] : std::vector<std::pair<std::string, PngSpec>>{
           {"interlaced", interlaced}, {"palette", palette}, {"4-bit gray", four_bit},
           {"transparency", transparent}, {"16-bit RGB", sixteen_rgb}}) {
    cv::Mat image;
    EXPECT_FALSE(DecodePngFast(EncodePng(spec, RandomRows(spec, 1)), &image)) << what;
    EXPECT_TRUE(image.empty()) << what;
  }
  // A 16-bit RGB frame still reads, through OpenCV.
  const std::string path = Path("rgb16.png");
  WriteFileAtomic(path, EncodePng(sixteen_rgb, RandomRows(sixteen_rgb, 1)));
  const cv::Mat gray = ReadGrayImage(path);
  EXPECT_EQ(gray.type(), CV_16UC1);
  EXPECT_EQ(gray.cols, 20);
}

// Every truncation and every single-byte change is refused (false, nothing decoded), never a
// crash: a changed byte breaks a chunk's CRC, its length or the signature. Image data that is
// wrong under correct CRCs is refused too, as libpng refuses it.
TEST_F(PngReader, CorruptFilesAreRefusedWithoutACrash) {
  PngSpec spec;
  spec.width = 40;
  spec.height = 12;
  const std::string png = EncodePng(spec, RandomRows(spec, 5));
  cv::Mat image;
  ASSERT_TRUE(DecodePngFast(png, &image));
  for (size_t length = 0; length < png.size(); ++length) {
    cv::Mat cut;
    EXPECT_FALSE(DecodePngFast(png.substr(0, length), &cut)) << "truncated to " << length;
  }
  std::mt19937 rng(11);
  int refused = 0, taken = 0;
  for (size_t i = 8; i < png.size(); ++i) {
    std::string bad = png;
    bad[i] = static_cast<char>(bad[i] ^ (1 + rng() % 255));
    cv::Mat decoded;
    if (DecodePngFast(bad, &decoded)) {
      ++taken;
    } else {
      ++refused;
      EXPECT_TRUE(decoded.empty());
    }
  }
  EXPECT_EQ(taken, 0);
  EXPECT_EQ(refused, static_cast<int>(png.size()) - 8);

  // Under correct CRCs: an IHDR that declares more rows than the image data holds.
  // The signature and an IHDR of 40 x height, then the 12-row image's chunks after its IHDR
  // (8 + 25 bytes).
  auto with_ihdr_height = [&](uint32_t height) {
    std::string ihdr;
    PutBigEndian32(&ihdr, 40);
    PutBigEndian32(&ihdr, height);
    ihdr += {8, 0, 0, 0, 0};
    std::string out = "\x89PNG\r\n\x1a\n";
    AppendChunk(&out, "IHDR", ihdr);
    return out + png.substr(8 + 25);
  };
  EXPECT_TRUE(DecodePngFast(with_ihdr_height(12), &image));
  // A small file that declares 40 x 1,000,000 px (more than its data can inflate to).
  cv::Mat none;
  EXPECT_FALSE(DecodePngFast(with_ihdr_height(1000000), &none));
  const std::string short_data = with_ihdr_height(13);
  cv::Mat refused_image;
  EXPECT_FALSE(DecodePngFast(short_data, &refused_image));
  EXPECT_TRUE(refused_image.empty());
  const std::string path = Path("short.png");
  WriteFileAtomic(path, short_data);
  EXPECT_TRUE(cv::imread(path, cv::IMREAD_ANYDEPTH).empty()) << "libpng refuses it too";
  EXPECT_NE(::mgps::testing::ErrorOf([&] { ReadGrayImage(path); }).find("cannot decode image"), std::string::npos);
}

}  // namespace
}  // namespace mgps
