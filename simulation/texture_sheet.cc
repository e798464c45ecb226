#include "simulation/texture_sheet.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace mgps {

cv::Mat RenderTexturePatch(const GroundTexture& texture, double x0_mm, double y0_mm, int width_px,
                           int height_px, double mm_per_px, int supersample) {
  if (width_px <= 0 || height_px <= 0 || supersample < 1 || !(mm_per_px > 0.0)) {
    throw std::invalid_argument("RenderTexturePatch: need positive size, scale and supersample");
  }
  cv::Mat image(height_px, width_px, CV_8UC1);
  const double step = mm_per_px / supersample;
  const double scale = 255.0 / (supersample * supersample);
  for (int j = 0; j < height_px; ++j) {
    uint8_t* row = image.ptr<uint8_t>(j);
    for (int i = 0; i < width_px; ++i) {
      double sum = 0.0;
      for (int b = 0; b < supersample; ++b) {
        const double y = y0_mm + j * mm_per_px + (b + 0.5) * step;
        for (int a = 0; a < supersample; ++a) {
          sum += texture.Albedo(x0_mm + i * mm_per_px + (a + 0.5) * step, y);
        }
      }
      row[i] = cv::saturate_cast<uint8_t>(std::lround(sum * scale));
    }
  }
  return image;
}

cv::Mat RenderContactSheet(uint64_t seed, int tile_px, double mm_per_px) {
  if (tile_px <= 0 || !(mm_per_px > 0.0)) {
    throw std::invalid_argument("RenderContactSheet: need positive tile size and scale");
  }
  const std::vector<TextureFamily> families = AllTextureFamilies();
  constexpr int kColumns = 4;
  const int margin = 8;
  const int label_px = 28;
  const int rows = (static_cast<int>(families.size()) + kColumns - 1) / kColumns;
  cv::Mat sheet(margin + rows * (tile_px + label_px + margin),
                margin + kColumns * (tile_px + margin), CV_8UC1, cv::Scalar(255));
  for (size_t k = 0; k < families.size(); ++k) {
    const int col = static_cast<int>(k) % kColumns;
    const int row = static_cast<int>(k) / kColumns;
    const int left = margin + col * (tile_px + margin);
    const int top = margin + row * (tile_px + label_px + margin);
    const auto texture = MakeGroundTexture(families[k], seed);
    const double origin_mm = -tile_px * mm_per_px / 3.0;
    RenderTexturePatch(*texture, origin_mm, origin_mm, tile_px, tile_px, mm_per_px, 2)
        .copyTo(sheet(cv::Rect(left, top, tile_px, tile_px)));
    char label[96];
    std::snprintf(label, sizeof(label), "%s  (%.0f mm)", TextureFamilyName(families[k]).c_str(),
                  tile_px * mm_per_px);
    cv::putText(sheet, label, cv::Point(left, top + tile_px + label_px - 9),
                cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0), 1, cv::LINE_AA);
  }
  return sheet;
}

}  // namespace mgps
