// Reading and writing frames and preview images, with errors that name the file.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace mgps {

// Reads a single-channel 8- or 16-bit image (colour is converted to gray). Throws FileError for a
// missing file or one OpenCV cannot decode.
cv::Mat ReadGrayImage(const std::string& path);

// Encodes by the path's extension (.png, .pgm, .tif, .jpg) and writes atomically.
void WriteImage(const std::string& path, const cv::Mat& image);

}  // namespace mgps
