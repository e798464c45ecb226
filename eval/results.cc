#include "eval/results.h"

#include <fstream>
#include <map>

#include "core/error.h"

namespace mgps {

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> cells(1);
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        cells.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        cells.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      cells.emplace_back();
    } else if (c != '\r') {
      cells.back() += c;
    }
  }
  return cells;
}

std::vector<QueryOutcome> ReadResultsCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "no such results file");
  std::string line;
  std::map<std::string, size_t> column;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line[0] != '#') break;
  }
  const std::vector<std::string> header = SplitCsvLine(line);
  for (size_t i = 0; i < header.size(); ++i) column[header[i]] = i;
  for (const char* need : {"image", "localized", "x_px", "y_px", "theta"})
    if (!column.count(need))
      throw FileError(path, std::string("not a locate results file: no column '") + need + "'");
  auto number = [&](const std::vector<std::string>& cells, const char* name, int at) -> double {
    auto it = column.find(name);
    if (it == column.end() || it->second >= cells.size() || cells[it->second].empty()) return 0.0;
    try {
      return std::stod(cells[it->second]);
    } catch (const std::exception&) {
      throw FileError(path + ":" + std::to_string(at), std::string("bad number in column ") + name);
    }
  };
  std::vector<QueryOutcome> out;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    const std::vector<std::string> cells = SplitCsvLine(line);
    if (cells.size() < header.size())
      throw FileError(path + ":" + std::to_string(line_no),
                      "expected " + std::to_string(header.size()) + " columns, got " +
                          std::to_string(cells.size()));
    QueryOutcome q;
    q.image = cells[column["image"]];
    q.localized = number(cells, "localized", line_no) != 0.0;
    if (q.localized) {
      q.map_from_frame = Rigid2(number(cells, "theta", line_no), number(cells, "x_px", line_no),
                                number(cells, "y_px", line_no));
    }
    q.inliers = static_cast<int>(number(cells, "inliers", line_no));
    q.confidence = number(cells, "confidence", line_no);
    if (column.count("reason")) q.reason = cells[column["reason"]];
    q.times_ms.features = number(cells, "t_features_ms", line_no);
    q.times_ms.projection = number(cells, "t_projection_ms", line_no);
    q.times_ms.search = number(cells, "t_search_ms", line_no);
    q.times_ms.voting = number(cells, "t_voting_ms", line_no);
    q.times_ms.ransac = number(cells, "t_ransac_ms", line_no);
    q.times_ms.total = number(cells, "t_total_ms", line_no);
    out.push_back(q);
  }
  if (out.empty()) throw FileError(path, "results file has no queries");
  return out;
}

}  // namespace mgps
