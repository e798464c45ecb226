#include "eval/results.h"

#include <filesystem>
#include <limits>
#include <utility>

#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;

std::vector<QueryOutcome> ReadResultsCsv(const std::string& path) {
  if (!fs::exists(path)) throw FileError(path, "no such results file");
  const CsvTable table = CsvTable::Read(path);
  table.Require({"image", "localized", "x_px", "y_px", "theta"}, "not a locate results file");
  std::vector<QueryOutcome> out;
  for (const CsvRow& row : table.rows()) {
    QueryOutcome q;
    q.image = row.Text("image");
    if (q.image.empty()) row.Fail("empty image name");
    q.localized = row.Integer("localized", 0, 1) == 1;
    if (q.localized) q.map_from_frame = Rigid2(row.Number("theta"), row.Coordinate("x_px"), row.Coordinate("y_px"));
    q.inliers = static_cast<int>(row.Integer("inliers", 0, std::numeric_limits<int>::max(), 0));
    q.confidence = row.Number("confidence", 0.0);
    q.reason = row.Text("reason");
    const std::pair<const char*, double StepTimes::*> steps[] = {
        {"t_features_ms", &StepTimes::features}, {"t_projection_ms", &StepTimes::projection},
        {"t_search_ms", &StepTimes::search},     {"t_voting_ms", &StepTimes::voting},
        {"t_ransac_ms", &StepTimes::ransac},     {"t_total_ms", &StepTimes::total}};
    for (const auto& [name, field] : steps) {
      q.times_ms.*field = row.Number(name, 0.0);
      if (q.times_ms.*field < 0) row.Fail(std::string("negative time in column ") + name);
    }
    out.push_back(q);
  }
  if (out.empty()) throw FileError(path, "results file has no queries");
  return out;
}

}  // namespace mgps
