// util/text: edit distance, name suggestions and Markdown table cells.
#include "util/text.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <sstream>

namespace mvhr {
namespace {

TEST(EditDistance, CountsInsertionsDeletionsAndSubstitutions) {
  EXPECT_EQ(edit_distance("", ""), 0u);
  EXPECT_EQ(edit_distance("abc", ""), 3u);
  EXPECT_EQ(edit_distance("kitten", "sitting"), 3u);
  EXPECT_EQ(edit_distance("flaw", "lawn"), 2u);
}

TEST(TableCell, FormatsFixedWithScaleAndDigits) {
  EXPECT_EQ(table_cell(0.0123, 1000), "12.3");
  EXPECT_EQ(table_cell(0.0123, 1000, 0), "12");
  EXPECT_EQ(table_cell(1.5, 1, 3), "1.500");
  EXPECT_EQ(table_cell(2.0 / 3, 1, 2), "0.67");
  EXPECT_EQ(table_cell(0.5), "0.5");
  EXPECT_EQ(table_cell(-0.25, 1, 2), "-0.25");
  EXPECT_EQ(table_cell(12345.678, 1, 0), "12346");
}

TEST(TableCell, AbsentIsAnEnDash) {
  EXPECT_EQ(table_cell(std::nullopt), "\xe2\x80\x93");  // U+2013, as the reports have always written it
  EXPECT_EQ(table_cell(std::nullopt, 1000, 3), "–");
}

TEST(TableCell, ScaleOneIsTheValueItself) {
  // The reports' cells without a scale must print exactly what `os << v` with the same precision prints.
  for (double v : {0.1, 1.0 / 3, 1e-9, 123456.789, -0.0, std::numeric_limits<double>::infinity()}) {
    std::ostringstream os;
    os.setf(std::ios::fixed);
    os.precision(3);
    os << v;
    EXPECT_EQ(table_cell(v, 1, 3), os.str()) << v;
  }
  EXPECT_EQ(table_cell(std::nan(""), 1, 2), "nan");
}

}  // namespace
}  // namespace mvhr
