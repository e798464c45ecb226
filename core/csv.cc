#include "core/csv.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {

std::string CsvQuote(const std::string& cell, bool always) {
  if (!always && cell.find_first_of(",\"\r\n") == std::string::npos) return cell;
  std::string q = "\"";
  for (char c : cell) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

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

std::string CsvRow::where() const { return layout_->path + ":" + std::to_string(line_); }

void CsvRow::Fail(const std::string& problem) const { throw FileError(where(), problem); }

const std::string* CsvRow::Cell(const std::string& column) const {
  const auto it = layout_->index.find(column);
  if (it == layout_->index.end() || it->second >= static_cast<int>(cells_.size())) return nullptr;
  return &cells_[it->second];
}

bool CsvRow::Empty(const std::string& column) const {
  const std::string* c = Cell(column);
  return !c || c->empty();
}

const std::string& CsvRow::Text(const std::string& column) const {
  static const std::string empty;
  const std::string* c = Cell(column);
  return c ? *c : empty;
}

double CsvRow::Number(const std::string& column) const {
  const std::string* c = Cell(column);
  if (!c || c->empty()) Fail("empty cell in column " + column);
  const char* begin = c->c_str();
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(begin, &end);
  if (end == begin || *end != '\0') Fail("bad number '" + *c + "' in column " + column);
  if (!std::isfinite(v)) Fail("non-finite value '" + *c + "' in column " + column);
  return v;
}

double CsvRow::Number(const std::string& column, double fallback) const {
  return Empty(column) ? fallback : Number(column);
}

double CsvRow::Coordinate(const std::string& column) const {
  const double v = Number(column);
  if (std::abs(v) > kMaxCoordinatePx)
    Fail("value " + Text(column) + " in column " + column + " is beyond the " +
         std::to_string(static_cast<long long>(kMaxCoordinatePx)) + " px any map holds");
  return v;
}

int64_t CsvRow::Integer(const std::string& column, int64_t lo, int64_t hi) const {
  const double v = Number(column);
  if (v != std::floor(v)) Fail("'" + Text(column) + "' in column " + column + " is not a whole number");
  if (v < static_cast<double>(lo) || v > static_cast<double>(hi))
    Fail("value " + Text(column) + " in column " + column + " is outside [" + std::to_string(lo) + ", " +
         std::to_string(hi) + "]");
  return static_cast<int64_t>(v);
}

int64_t CsvRow::Integer(const std::string& column, int64_t lo, int64_t hi, int64_t fallback) const {
  return Empty(column) ? fallback : Integer(column, lo, hi);
}

CsvTable CsvTable::Read(const std::string& path, const std::string& key_column,
                        const std::string& default_header) {
  return Parse(path, ReadFileBytes(path), key_column, default_header);
}

CsvTable CsvTable::Parse(const std::string& path, const std::string& text, const std::string& key_column,
                         const std::string& default_header) {
  CsvTable t;
  auto layout = std::make_shared<CsvLayout>();
  layout->path = path;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  bool have_header = false;
  bool legacy = false;
  auto set_header = [&](const std::vector<std::string>& names, int at) {
    const std::string where = path + ":" + std::to_string(at);
    for (size_t i = 0; i < names.size(); ++i) {
      if (names[i].empty()) throw FileError(where, "header has an empty column name (column " + std::to_string(i + 1) + ")");
      if (!layout->index.emplace(names[i], static_cast<int>(i)).second)
        throw FileError(where, "header names column '" + names[i] + "' twice");
    }
    t.header_ = names;
    t.header_line_ = at;
    have_header = true;
  };
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> cells = SplitCsvLine(line);
    if (!have_header) {
      const bool is_header = key_column.empty() || std::find(cells.begin(), cells.end(), key_column) != cells.end();
      if (is_header || default_header.empty()) {
        set_header(cells, line_no);
        continue;
      }
      set_header(SplitCsvLine(default_header), 0);
      legacy = true;
    }
    if (cells == t.header_) continue;  // a repeated header (concatenated files)
    const size_t want = t.header_.size();
    if (cells.size() > want || (!legacy && cells.size() != want))
      throw FileError(path + ":" + std::to_string(line_no),
                      "expected " + std::to_string(want) + " fields (as the header at line " +
                          std::to_string(t.header_line_) + " names), got " + std::to_string(cells.size()));
    CsvRow row;
    row.line_ = line_no;
    row.cells_ = std::move(cells);
    t.rows_.push_back(std::move(row));
  }
  if (!have_header) throw FileError(path, "empty table: no header line");
  t.layout_ = layout;
  for (CsvRow& r : t.rows_) r.layout_ = layout;
  return t;
}

int CsvTable::Column(const std::string& column) const {
  const auto it = layout_->index.find(column);
  return it == layout_->index.end() ? -1 : it->second;
}

void CsvTable::Require(std::initializer_list<const char*> columns, const std::string& what) const {
  for (const char* c : columns) {
    if (Has(c)) continue;
    std::string names;
    for (const std::string& h : header_) names += (names.empty() ? "" : ",") + h;
    throw FileError(path() + ":" + std::to_string(header_line_),
                    what + ": no column '" + c + "' (the header names " + names + ")");
  }
}

}  // namespace mgps
