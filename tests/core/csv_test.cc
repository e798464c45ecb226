// CsvTable: columns bound by header name, typed cells and FILE:LINE errors.
#include <cmath>
#include <functional>
#include <string>

#include <gtest/gtest.h>

#include "core/csv.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace mgps {
namespace {

using ::mgps::testing::ErrorOf;

TEST(CsvTable, BindsColumnsByNameInAnyOrder) {
  const CsvTable t = CsvTable::Parse("t.csv", "# note\nb,a,\"c\"\n\n2,1,\"x,y\"\n# mid\n4,3,z\n");
  ASSERT_EQ(t.rows().size(), 2u);
  EXPECT_EQ(t.header_line(), 2);
  EXPECT_EQ(t.Column("a"), 1);
  EXPECT_EQ(t.Column("nope"), -1);
  EXPECT_DOUBLE_EQ(t.rows()[0].Number("a"), 1.0);
  EXPECT_DOUBLE_EQ(t.rows()[0].Number("b"), 2.0);
  EXPECT_EQ(t.rows()[0].Text("c"), "x,y");
  EXPECT_EQ(t.rows()[1].line(), 6);
  EXPECT_EQ(t.rows()[1].where(), "t.csv:6");
  EXPECT_DOUBLE_EQ(t.rows()[1].Number("absent", -1.0), -1.0);
  EXPECT_TRUE(t.rows()[1].Empty("absent"));
}

TEST(CsvTable, RefusesBadTablesAndCellsWithFileAndLine) {
  EXPECT_NE(ErrorOf([] { CsvTable::Parse("t.csv", "a,b\n1,2\n").Require({"a", "c"}, "need"); })
                .find("t.csv:1: need: no column 'c'"),
            std::string::npos);
  EXPECT_NE(ErrorOf([] { CsvTable::Parse("t.csv", "a,a\n1,2\n"); }).find("twice"), std::string::npos);
  EXPECT_NE(ErrorOf([] { CsvTable::Parse("t.csv", "a,b\n1,2\n3\n"); }).find("t.csv:3: expected 2 fields"),
            std::string::npos);
  EXPECT_NE(ErrorOf([] { CsvTable::Parse("t.csv", "a,b\n1,2,3\n"); }).find("t.csv:2"), std::string::npos);
  EXPECT_NE(ErrorOf([] { CsvTable::Parse("t.csv", ""); }).find("no header"), std::string::npos);
  const CsvTable t = CsvTable::Parse("t.csv", "x,n\nnan,1.5\ninf,-3\n1e8,\n2x,7\n");
  const std::vector<CsvRow>& r = t.rows();
  EXPECT_NE(ErrorOf([&] { r[0].Number("x"); }).find("t.csv:2: non-finite"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { r[1].Number("x"); }).find("t.csv:3: non-finite"), std::string::npos);
  EXPECT_DOUBLE_EQ(r[2].Number("x"), 1e8);
  EXPECT_NE(ErrorOf([&] { r[2].Coordinate("x"); }).find("t.csv:4"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { r[2].Number("n"); }).find("empty cell"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { r[3].Number("x"); }).find("bad number '2x'"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { r[0].Integer("n", 0, 10); }).find("whole number"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { r[1].Integer("n", 0, 10); }).find("outside"), std::string::npos);
  EXPECT_EQ(r[3].Integer("n", 0, 10), 7);
}

TEST(CsvTable, LegacyFilesWithoutAHeaderUseTheDefault) {
  const CsvTable t = CsvTable::Parse("f.csv", "0,a.png,5\n", "index", "index,file,timestamp_us,gt_x");
  EXPECT_EQ(t.header_line(), 0);
  ASSERT_EQ(t.rows().size(), 1u);
  EXPECT_EQ(t.rows()[0].Text("file"), "a.png");
  EXPECT_TRUE(t.rows()[0].Empty("gt_x"));
  // With a header, the default is not used.
  const CsvTable h = CsvTable::Parse("f.csv", "file,index\na.png,3\n", "index", "index,file");
  EXPECT_EQ(h.rows()[0].Number("index"), 3.0);
}

}  // namespace
}  // namespace mgps
