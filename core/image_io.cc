#include "core/image_io.h"

#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {

cv::Mat ReadGrayImage(const std::string& path) {
  if (!std::filesystem::exists(path)) throw FileError(path, "no such image file");
  cv::Mat image = cv::imread(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR);
  if (image.empty()) throw FileError(path, "cannot decode image (corrupt or unsupported format)");
  if (image.channels() == 3) {
    cv::cvtColor(image, image, cv::COLOR_BGR2GRAY);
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
