#include "core/csv.h"

#include <gtest/gtest.h>

namespace pace {
namespace {

TEST(Csv, SplitsTrimmedCellsAndKeepsATrailingEmptyOne) {
  EXPECT_EQ(split_csv_line("a, b ,,c,"), (std::vector<std::string>{"a", "b", "", "c", ""}));
  EXPECT_EQ(split_csv_line("file.hdf5:demo_3,1\r"), (std::vector<std::string>{"file.hdf5:demo_3", "1"}));
  EXPECT_EQ(trim_blanks(" \t x y \r"), "x y");
}

TEST(Csv, RowsSkipBlankAndCommentLinesAndCountEveryLine) {
  auto rows = csv_rows("# note\nepisode,success\n\n  \ndemo_0, 1\n#x\ndemo_1,0");
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].row, "row 2");
  EXPECT_EQ(rows[1].cells, (std::vector<std::string>{"demo_0", "1"}));
  EXPECT_EQ(rows[1].row, "row 5");
  EXPECT_EQ(rows[2].row, "row 7");
}

TEST(Csv, QuotesOnlyCellsThatNeedIt) {
  EXPECT_EQ(csv_cell("demo_0"), "demo_0");
  EXPECT_EQ(csv_cell("a,b"), "\"a,b\"");
  EXPECT_EQ(csv_cell("say \"hi\""), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(csv_cell("two\nlines"), "\"two\nlines\"");
}

}  // namespace
}  // namespace pace
