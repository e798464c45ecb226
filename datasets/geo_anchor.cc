#include "datasets/geo_anchor.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <map>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;


void WriteGeoAnchor(const std::string& path, const GeoAnchor& a, const std::vector<std::string>& comment) {
  std::ostringstream t;
  for (const std::string& c : comment) t << "# " << c << "\n";
  t << std::setprecision(12) << "latitude_deg " << a.latitude_deg << "\nlongitude_deg " << a.longitude_deg
    << "\nheight_m " << a.height_m << "\nazimuth_deg " << a.azimuth_deg << "\n";
  WriteFileAtomic(path, t.str());
}

std::optional<GeoAnchor> ReadGeoAnchor(const std::string& path) {
  if (!fs::exists(path)) return std::nullopt;
  std::istringstream in(ReadFileBytes(path));
  std::map<std::string, double> value;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    std::string key, v, extra;
    if (!(fields >> key >> v) || (fields >> extra))
      throw FileError(path + ":" + std::to_string(n), "malformed line '" + line + "' (expected KEY VALUE)");
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (*end || !std::isfinite(x)) throw FileError(path + ":" + std::to_string(n), key + ": not a finite number: '" + v + "'");
    value[key] = x;
  }
  GeoAnchor a;
  for (const auto& [key, field] : {std::pair<const char*, double*>{"latitude_deg", &a.latitude_deg},
                                   {"longitude_deg", &a.longitude_deg},
                                   {"height_m", &a.height_m},
                                   {"azimuth_deg", &a.azimuth_deg}}) {
    auto it = value.find(key);
    if (it == value.end()) throw FileError(path, std::string("no '") + key + "' line");
    *field = it->second;
  }
  const std::string problem = GeoAnchorProblem(a);
  if (!problem.empty()) throw FileError(path, "geo anchor " + problem);
  return a;
}

}  // namespace mgps
