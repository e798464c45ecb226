// Reading and writing frames and preview images, with errors that name the file.
#pragma once

#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

namespace mgps {

// The size a PNG, PNM (PGM, PPM) or JPEG file's header declares, read without decoding (a few
// bytes; JPEG: up to its frame header). False for other formats or a header it cannot parse.
bool PeekImageSize(const std::string& path, int* width, int* height);

// Reads a single-channel 8- or 16-bit image (colour is converted to gray). Throws FileError for a
// missing file or one OpenCV cannot decode. max_pixels > 0 refuses (FileError naming the size)
// an image of more pixels, before decoding where PeekImageSize knows the format (a small file
// can declare a huge image), else after.
cv::Mat ReadGrayImage(const std::string& path, int64_t max_pixels = 0);

// Encodes by the path's extension (.png, .pgm, .tif, .jpg) and writes atomically.
void WriteImage(const std::string& path, const cv::Mat& image);

}  // namespace mgps
