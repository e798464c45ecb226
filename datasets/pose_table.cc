#include "datasets/pose_table.h"

#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <sstream>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"

namespace mgps {
namespace {

// Largest frame scale a table may hold (camera 100 x higher than nominal): beyond, corrupt.
constexpr double kMaxPoseScale = 100.0;

}  // namespace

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
  const CsvTable table = CsvTable::Read(path, "index");
  table.Require({"index", "x", "y", "theta"}, "a pose table needs index,x,y,theta");
  std::vector<FramePose> poses;
  std::map<FrameId, int> seen;  // index -> line
  for (const CsvRow& row : table.rows()) {
    FramePose p;
    p.index = static_cast<FrameId>(row.Integer("index", 0, std::numeric_limits<FrameId>::max()));
    p.map_from_frame = Rigid2(row.Number("theta"), row.Coordinate("x"), row.Coordinate("y"));
    p.component = static_cast<int>(row.Integer("component", -1, std::numeric_limits<int>::max(), 0));
    p.region = static_cast<int>(row.Integer("region", -1, std::numeric_limits<int>::max(), -1));
    p.residual = row.Number("residual", -1.0);
    p.scale = row.Number("scale", 1.0);
    if (!(p.scale > 0 && p.scale <= kMaxPoseScale))
      row.Fail("scale " + row.Text("scale") + " is outside (0, " + std::to_string(int(kMaxPoseScale)) + "]");
    const auto [it, fresh] = seen.emplace(p.index, row.line());
    if (!fresh)
      row.Fail("duplicate frame index " + std::to_string(p.index) + " (first at line " + std::to_string(it->second) + ")");
    poses.push_back(p);
  }
  return poses;
}

}  // namespace mgps
