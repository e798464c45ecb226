// A fast PNG decoder for the frames mgps reads most: non-interlaced 8- or 16-bit gray and 8-bit
// RGB, inflated by libdeflate with a vectorised unfilter. It gives the same pixels as OpenCV's
// imread (libpng) and leaves every other PNG to it.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace mgps {

// Decodes `bytes`, a whole PNG file, into *image: CV_8UC1 or CV_16UC1 (native byte order) for
// gray, CV_8UC3 in RGB order for colour. Returns false, *image untouched, for anything it leaves
// to libpng: another colour type or bit depth, interlacing, transparency (tRNS), an unknown
// critical chunk, and any file that is not a clean PNG (a bad CRC, truncation, image data that
// does not inflate to the declared size). Those files go to OpenCV, which decodes or rejects
// them as before. Never throws for bad input.
bool DecodePngFast(const std::string& bytes, cv::Mat* image);

}  // namespace mgps
