#include "datasets/pose_table.h"

#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {

void WritePoseTable(const std::string& path, const std::vector<FramePose>& poses,
                    const std::vector<std::string>& comment) {
  std::ostringstream t;
  for (const std::string& c : comment) t << "# " << c << "\n";
  t << "index,x,y,theta,component,region,residual,scale\n";
  char line[256];
  for (const FramePose& p : poses) {
    std::snprintf(line, sizeof(line), "%d,%.6f,%.6f,%.12f,%d,%d,%.4f,%.8f\n", p.index,
                  p.map_from_frame.t.x(), p.map_from_frame.t.y(), p.map_from_frame.theta,
                  p.component, p.region, p.residual, p.scale);
    t << line;
  }
  WriteFileAtomic(path, t.str());
}

std::vector<FramePose> ReadPoseTable(const std::string& path) {
  std::istringstream in(ReadFileBytes(path));
  std::vector<FramePose> poses;
  std::string line;
  int line_no = 0;
  bool header = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    if (!header) {
      if (line.rfind("index,x,y,theta", 0) != 0)
        throw FileError(path, "line " + std::to_string(line_no) +
                                  ": expected a header starting index,x,y,theta");
      header = true;
      continue;
    }
    std::vector<std::string> cells;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) cells.push_back(cell);
    if (cells.size() < 4)
      throw FileError(path, "line " + std::to_string(line_no) + ": fewer than 4 columns");
    auto number = [&](size_t k, double fallback) {
      if (k >= cells.size() || cells[k].empty()) return fallback;
      char* end = nullptr;
      const double v = std::strtod(cells[k].c_str(), &end);
      if (*end) throw FileError(path, "line " + std::to_string(line_no) + ": bad number '" +
                                          cells[k] + "'");
      return v;
    };
    FramePose p;
    p.index = static_cast<FrameId>(number(0, 0));
    p.map_from_frame = Rigid2(number(3, 0), number(1, 0), number(2, 0));
    p.component = static_cast<int>(number(4, 0));
    p.region = static_cast<int>(number(5, -1));
    p.residual = number(6, -1);
    p.scale = number(7, 1.0);
    if (!(p.scale > 0)) throw FileError(path, "line " + std::to_string(line_no) + ": scale must be positive");
    poses.push_back(p);
  }
  if (!header) throw FileError(path, "no header line (index,x,y,theta,...)");
  return poses;
}

}  // namespace mgps
