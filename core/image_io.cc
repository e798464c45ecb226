#include "core/image_io.h"

#include <cstring>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/png_reader.h"

namespace mgps {

namespace {

uint32_t BigEndian(const unsigned char* p, int bytes) {
  uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = (v << 8) | p[i];
  return v;
}

// Header size of a PNM (P1-P6): magic, then width and height as decimals, '#' comments skipped.
bool PeekPnm(std::istream& in, int* width, int* height) {
  int values[2];
  for (int& v : values) {
    int c = in.get();
    for (;;) {
      if (c == '#') {
        while (c != '\n' && c != EOF) c = in.get();
      } else if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
        c = in.get();
      } else {
        break;
      }
    }
    if (c < '0' || c > '9') return false;
    int64_t n = 0;
    while (c >= '0' && c <= '9') {
      n = 10 * n + (c - '0');
      if (n > (int64_t(1) << 30)) return false;
      c = in.get();
    }
    v = static_cast<int>(n);
  }
  *width = values[0];
  *height = values[1];
  return true;
}

// JPEG: markers up to the first start-of-frame (SOF0..SOF15 but DHT, JPG, DAC).
bool PeekJpeg(std::istream& in, int* width, int* height) {
  for (int segments = 0; segments < 1000; ++segments) {
    int c = in.get();
    if (c != 0xFF) return false;
    while (c == 0xFF) c = in.get();
    if (c == EOF || c == 0xD9 || c == 0xDA) return false;  // end of image, or scan data: no SOF
    if (c == 0x01 || (c >= 0xD0 && c <= 0xD7)) continue;   // markers without a length
    unsigned char len[2];
    if (!in.read(reinterpret_cast<char*>(len), 2)) return false;
    const uint32_t length = BigEndian(len, 2);
    if (length < 2) return false;
    if (c >= 0xC0 && c <= 0xCF && c != 0xC4 && c != 0xC8 && c != 0xCC) {
      unsigned char sof[5];
      if (length < 7 || !in.read(reinterpret_cast<char*>(sof), 5)) return false;
      *height = static_cast<int>(BigEndian(sof + 1, 2));
      *width = static_cast<int>(BigEndian(sof + 3, 2));
      return true;
    }
    in.seekg(length - 2, std::ios::cur);
    if (!in) return false;
  }
  return false;
}

// Whether the file starts with the PNG signature.
bool IsPngFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char head[8];
  return in.read(head, 8) && std::memcmp(head, "\x89PNG\r\n\x1a\n", 8) == 0;
}

// The largest PNG file the fast decoder reads into memory (a frame is a few MiB).
constexpr uint64_t kMaxImageFileBytes = uint64_t(1) << 30;

}  // namespace

bool PeekImageSize(const std::string& path, int* width, int* height) {
  std::ifstream in(path, std::ios::binary);
  unsigned char head[24];
  if (!in.read(reinterpret_cast<char*>(head), 2)) return false;
  if (head[0] == 0x89 && head[1] == 'P') {
    if (!in.read(reinterpret_cast<char*>(head + 2), 22)) return false;
    if (std::memcmp(head + 1, "PNG\r\n\x1a\n", 7) != 0 || std::memcmp(head + 12, "IHDR", 4) != 0) return false;
    const uint32_t w = BigEndian(head + 16, 4), h = BigEndian(head + 20, 4);
    if (w > (1u << 30) || h > (1u << 30)) return false;
    *width = static_cast<int>(w);
    *height = static_cast<int>(h);
    return true;
  }
  if (head[0] == 'P' && head[1] >= '1' && head[1] <= '6') return PeekPnm(in, width, height);
  if (head[0] == 0xFF && head[1] == 0xD8) return PeekJpeg(in, width, height);
  return false;
}

cv::Mat ReadGrayImage(const std::string& path, int64_t max_pixels) {
  if (!std::filesystem::exists(path)) throw FileError(path, "no such image file");
  auto too_large = [&](int64_t w, int64_t h) {
    return FileError(path, "image is " + std::to_string(w) + "x" + std::to_string(h) + " px, more than the " +
                               std::to_string(max_pixels) + " px allowed here");
  };
  int peek_w = 0, peek_h = 0;
  if (max_pixels > 0 && PeekImageSize(path, &peek_w, &peek_h) && int64_t(peek_w) * peek_h > max_pixels)
    throw too_large(peek_w, peek_h);
  // PNG frames (what the generator writes, and most captures) go to the fast decoder first; it
  // gives libpng's pixels and leaves every file it does not take to OpenCV.
  cv::Mat image;
  bool rgb = false;
  if (IsPngFile(path)) {
    rgb = DecodePngFast(ReadFileBytes(path, kMaxImageFileBytes), &image) && image.channels() == 3;
  }
  if (image.empty()) image = cv::imread(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR);
  if (image.empty()) throw FileError(path, "cannot decode image (corrupt or unsupported format)");
  if (max_pixels > 0 && int64_t(image.cols) * image.rows > max_pixels) throw too_large(image.cols, image.rows);
  if (image.channels() == 3) {
    cv::cvtColor(image, image, rgb ? cv::COLOR_RGB2GRAY : cv::COLOR_BGR2GRAY);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, image, cv::COLOR_BGRA2GRAY);
  }
  if (image.depth() != CV_8U && image.depth() != CV_16U)
    throw FileError(path, "unsupported pixel depth (want 8 or 16 bit)");
  return image;
}

void WriteImage(const std::string& path, const cv::Mat& image) {
  std::string ext = std::filesystem::path(path).extension().string();
  if (ext.empty()) throw FileError(path, "image path needs an extension");
  std::vector<uchar> buffer;
  if (!cv::imencode(ext, image, buffer)) throw FileError(path, "cannot encode image");
  WriteFileAtomic(path, std::string(buffer.begin(), buffer.end()));
}

}  // namespace mgps
