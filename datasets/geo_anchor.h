// WORK/geo_anchor.txt: where a mapped map lies on the globe (written by `mgps georef`, read by
// `mgps build-db` for a map built from WORK/poses.csv). "key value" lines after '#' comments:
// latitude_deg, longitude_deg, height_m of map pixel (0, 0), azimuth_deg of the map x axis
// (clockwise from north; the map y axis 90 degrees clockwise from it).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "datasets/capture.h"

namespace mgps {

void WriteGeoAnchor(const std::string& path, const GeoAnchor& anchor, const std::vector<std::string>& comment);
// nullopt if there is no file; throws FileError for a malformed one or values out of range
// (GeoAnchorProblem).
std::optional<GeoAnchor> ReadGeoAnchor(const std::string& path);

}  // namespace mgps
