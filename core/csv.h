// Reading the text tables of mgps (frames.csv, poses.csv, results.csv, eval.csv) by column name.
//
// A table is a header line naming its columns, then one row per line; blank lines and lines
// starting with '#' are skipped. Cells are split at commas; double quotes protect commas and ""
// is a quote (what the writers of results.csv produce). Columns are bound by the header's names,
// never by position, so reordered columns are read right and added columns are ignored; a
// missing required column is refused. Every error is a FileError whose path is "FILE:LINE".
#pragma once

#include <cstdint>
#include <initializer_list>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace mgps {

// Largest coordinate magnitude, px, that readers accept for a pose or a feature (map or frame
// pixels): 1e7 px is 1.6 km at 0.16 mm/px, far beyond any map, and small enough that voting
// cells and float storage stay exact.
constexpr double kMaxCoordinatePx = 1e7;

// One CSV cell as the writers write it: in double quotes (a quote inside doubled) when it holds
// a comma, quote or line break, or always when `always`; as it is otherwise. SplitCsvLine reads
// it back.
std::string CsvQuote(const std::string& cell, bool always = false);

// Splits one CSV line (double quotes protect commas; "" is a quote; '\r' is dropped).
std::vector<std::string> SplitCsvLine(const std::string& line);

class CsvTable;
// The file and its column names, shared by a table's rows.
struct CsvLayout {
  std::string path;
  std::map<std::string, int> index;
};

// One data row of a CsvTable. Typed getters throw FileError("FILE:LINE", "... column NAME").
class CsvRow {
 public:
  // "FILE:LINE", the path of the errors about this row.
  std::string where() const;
  int line() const { return line_; }
  // True when the column is absent from the header or its cell is empty.
  bool Empty(const std::string& column) const;
  // The cell text ("" when the column is absent).
  const std::string& Text(const std::string& column) const;
  // A finite number; an empty cell or absent column is an error.
  double Number(const std::string& column) const;
  // A finite number, or `fallback` when the cell is empty or the column absent.
  double Number(const std::string& column, double fallback) const;
  // A finite number with |value| <= kMaxCoordinatePx (a pose or feature coordinate).
  double Coordinate(const std::string& column) const;
  // A whole number in [lo, hi] (written as an integer, e.g. "12", not "12.5").
  int64_t Integer(const std::string& column, int64_t lo, int64_t hi) const;
  int64_t Integer(const std::string& column, int64_t lo, int64_t hi, int64_t fallback) const;
  // Throws FileError(where(), problem).
  [[noreturn]] void Fail(const std::string& problem) const;

 private:
  friend class CsvTable;
  const std::string* Cell(const std::string& column) const;
  std::shared_ptr<const CsvLayout> layout_;
  int line_ = 0;
  std::vector<std::string> cells_;
};

class CsvTable {
 public:
  // Reads path. When `default_header` is given and the first line is not a header (it does not
  // name `key_column`), the file is read as if it started with default_header (legacy files
  // without a header); rows may then have fewer cells than the default header. Otherwise the
  // first line is the header and every row must have exactly as many cells as it. Throws
  // FileError for a missing file, an empty header, repeated column names or a row whose cell
  // count differs.
  static CsvTable Read(const std::string& path, const std::string& key_column = "",
                       const std::string& default_header = "");
  // The same over text already in memory; errors name `path`.
  static CsvTable Parse(const std::string& path, const std::string& text,
                        const std::string& key_column = "", const std::string& default_header = "");

  const std::string& path() const { return layout_->path; }
  // Column names in file order.
  const std::vector<std::string>& header() const { return header_; }
  // Line of the header in the file (0 for a headerless legacy file).
  int header_line() const { return header_line_; }
  bool Has(const std::string& column) const { return layout_->index.count(column) > 0; }
  // Column position, -1 when absent.
  int Column(const std::string& column) const;
  // Throws FileError("FILE:HEADER_LINE", "no column 'NAME' (the header names ...)") for the
  // first of `columns` the header lacks; `what` says which file kind needs them.
  void Require(std::initializer_list<const char*> columns, const std::string& what) const;
  const std::vector<CsvRow>& rows() const { return rows_; }

 private:
  std::shared_ptr<const CsvLayout> layout_;
  std::vector<std::string> header_;
  int header_line_ = 0;
  std::vector<CsvRow> rows_;
};

}  // namespace mgps
