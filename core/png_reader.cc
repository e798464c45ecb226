#include "core/png_reader.h"

#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include <libdeflate.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mgps {

namespace {

uint32_t BigEndian32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | uint32_t(p[3]);
}

// libpng's default limit on either side (png_set_user_limits): larger images are its to refuse.
constexpr uint32_t kMaxSide = 1000000;
// The most inflated bytes this reader allocates; a larger image goes to OpenCV and its limits.
constexpr uint64_t kMaxInflatedBytes = uint64_t(1) << 31;
// The most a deflate stream can expand (258 bytes from every 2 bits of a block, about 1032:1).
constexpr uint64_t kMaxDeflateRatio = 1032;

libdeflate_decompressor* ThreadDecompressor() {
  thread_local std::unique_ptr<libdeflate_decompressor, void (*)(libdeflate_decompressor*)> decompressor(
      libdeflate_alloc_decompressor(), libdeflate_free_decompressor);
  return decompressor.get();
}

int Paeth(int a, int b, int c) {
  const int p = a + b - c;
  const int pa = p > a ? p - a : a - p, pb = p > b ? p - b : b - p, pc = p > c ? p - c : c - p;
  if (pa <= pb && pa <= pc) return a;
  return pb <= pc ? b : c;
}

// Sub: out[x] = raw[x] + out[x - bpp], a running sum per byte lane. For 1 and 2 bytes per pixel
// 16 bytes at a time: a prefix sum in log steps, plus the last pixel of the block before.
void UnfilterSub(const uint8_t* raw, uint8_t* out, size_t n, int bpp) {
  size_t x = 0;
#if defined(__SSE2__)
  if (bpp == 1 || bpp == 2) {
    __m128i carry = _mm_setzero_si128();
    for (; x + 16 <= n; x += 16) {
      __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(raw + x));
      if (bpp == 1) v = _mm_add_epi8(v, _mm_slli_si128(v, 1));
      v = _mm_add_epi8(v, _mm_slli_si128(v, 2));
      v = _mm_add_epi8(v, _mm_slli_si128(v, 4));
      v = _mm_add_epi8(v, _mm_slli_si128(v, 8));
      v = _mm_add_epi8(v, carry);
      _mm_storeu_si128(reinterpret_cast<__m128i*>(out + x), v);
      // The block's last pixel, in every lane of its bytes.
      carry = bpp == 1 ? _mm_set1_epi8(static_cast<char>(out[x + 15]))
                       : _mm_set1_epi16(static_cast<short>(out[x + 14] | (out[x + 15] << 8)));
    }
  }
#endif
  for (; x < n; ++x) out[x] = static_cast<uint8_t>(raw[x] + (x >= size_t(bpp) ? out[x - bpp] : 0));
}

// Undoes one row's filter (PNG filter method 0). prev is the row above, unfiltered (zeros for the
// first row). False for an unknown filter type.
bool UnfilterRow(int filter, const uint8_t* raw, const uint8_t* prev, uint8_t* out, size_t n, int bpp) {
  switch (filter) {
    case 0:
      std::memcpy(out, raw, n);
      return true;
    case 1:
      UnfilterSub(raw, out, n, bpp);
      return true;
    case 2:
      for (size_t x = 0; x < n; ++x) out[x] = static_cast<uint8_t>(raw[x] + prev[x]);
      return true;
    case 3:
      for (size_t x = 0; x < n; ++x) {
        const int left = x >= size_t(bpp) ? out[x - bpp] : 0;
        out[x] = static_cast<uint8_t>(raw[x] + ((left + prev[x]) >> 1));
      }
      return true;
    case 4:
      for (size_t x = 0; x < n; ++x) {
        const bool inside = x >= size_t(bpp);
        out[x] = static_cast<uint8_t>(raw[x] + Paeth(inside ? out[x - bpp] : 0, prev[x], inside ? prev[x - bpp] : 0));
      }
      return true;
    default:
      return false;
  }
}

}  // namespace

bool DecodePngFast(const std::string& bytes, cv::Mat* image) {
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t size = bytes.size();
  if (size < 8 || std::memcmp(data, kSignature, 8) != 0) return false;

  uint32_t width = 0, height = 0;
  int depth = 0, color_type = -1;
  std::vector<std::pair<const unsigned char*, size_t>> idat;
  bool idat_ended = false, ended = false;
  for (size_t pos = 8; !ended;) {
    if (size - pos < 12) return false;  // truncated: no IEND
    const uint32_t length = BigEndian32(data + pos);
    if (length > 0x7fffffffu || size - pos - 12 < length) return false;
    const unsigned char* type = data + pos + 4;
    const unsigned char* body = type + 4;
    if (libdeflate_crc32(0, type, length + 4) != BigEndian32(body + length)) return false;
    const bool first = pos == 8;
    pos += 12 + size_t(length);
    if (first != (std::memcmp(type, "IHDR", 4) == 0)) return false;
    if (first) {
      if (length != 13) return false;
      width = BigEndian32(body);
      height = BigEndian32(body + 4);
      depth = body[8];
      color_type = body[9];
      // Compression, filter method, interlace: only 0, 0, none.
      if (body[10] != 0 || body[11] != 0 || body[12] != 0) return false;
      if (width == 0 || height == 0 || width > kMaxSide || height > kMaxSide) return false;
      const bool gray = color_type == 0 && (depth == 8 || depth == 16);
      const bool rgb = color_type == 2 && depth == 8;
      if (!gray && !rgb) return false;
    } else if (std::memcmp(type, "IDAT", 4) == 0) {
      if (idat_ended) return false;
      idat.emplace_back(body, length);
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      ended = true;
    } else {
      if (!idat.empty()) idat_ended = true;
      if (std::memcmp(type, "tRNS", 4) == 0) return false;  // transparency: libpng adds alpha
      const bool critical = (type[0] & 0x20) == 0;
      if (critical && !(color_type == 2 && std::memcmp(type, "PLTE", 4) == 0)) return false;
    }
  }
  if (idat.empty()) return false;

  const int channels = color_type == 2 ? 3 : 1;
  const int bpp = channels * depth / 8;
  const size_t row_bytes = size_t(width) * bpp;
  const uint64_t inflated_bytes = uint64_t(height) * (row_bytes + 1);
  if (inflated_bytes > kMaxInflatedBytes) return false;

  std::string joined;
  const unsigned char* stream = idat[0].first;
  size_t stream_bytes = idat[0].second;
  if (idat.size() > 1) {
    size_t total = 0;
    for (const auto& chunk : idat) total += chunk.second;
    joined.reserve(total);
    for (const auto& chunk : idat) joined.append(reinterpret_cast<const char*>(chunk.first), chunk.second);
    stream = reinterpret_cast<const unsigned char*>(joined.data());
    stream_bytes = joined.size();
  }
  // Deflate expands at most 1032:1, so a small file that declares a huge image is refused
  // before anything is allocated for it.
  if (inflated_bytes > kMaxDeflateRatio * uint64_t(stream_bytes) + 1024) return false;
  std::unique_ptr<uint8_t[]> inflated(new uint8_t[inflated_bytes]);
  if (libdeflate_zlib_decompress(ThreadDecompressor(), stream, stream_bytes, inflated.get(), inflated_bytes,
                                 nullptr) != LIBDEFLATE_SUCCESS)
    return false;

  cv::Mat out(static_cast<int>(height), static_cast<int>(width),
              depth == 16 ? CV_16UC1 : (channels == 3 ? CV_8UC3 : CV_8UC1));
  const std::vector<uint8_t> zeros(row_bytes, 0);
  for (uint32_t y = 0; y < height; ++y) {
    const uint8_t* raw = inflated.get() + size_t(y) * (row_bytes + 1);
    const uint8_t* prev = y == 0 ? zeros.data() : out.ptr<uint8_t>(static_cast<int>(y) - 1);
    if (!UnfilterRow(raw[0], raw + 1, prev, out.ptr<uint8_t>(static_cast<int>(y)), row_bytes, bpp)) return false;
  }
  if (depth == 16) {
    for (int y = 0; y < out.rows; ++y) {
      uint8_t* row = out.ptr<uint8_t>(y);
      for (size_t x = 0; x + 1 < row_bytes; x += 2) {
        const uint16_t value = static_cast<uint16_t>((row[x] << 8) | row[x + 1]);
        std::memcpy(row + x, &value, 2);
      }
    }
  }
  *image = out;
  return true;
}

}  // namespace mgps
