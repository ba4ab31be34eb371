#pragma once
// The small CSV dialect of the project's hand-written files (phase boundaries, episode
// outcomes) and of the tables it writes (credit export): comma-separated cells, trimmed of
// blanks; a written cell with a comma, a quote or a line break is quoted, RFC 4180 style.
#include <string>
#include <vector>

namespace pace {

std::string trim_blanks(const std::string& s);  // spaces, tabs and '\r' at either end
// "a, b,,c," -> {"a", "b", "", "c", ""}; cells are trimmed, quotes are not interpreted.
std::vector<std::string> split_csv_line(const std::string& line);
// The lines of a text that hold cells: blank lines and lines starting with '#' are skipped;
// `row` is "row N", N counting every line from 1, for error messages.
struct CsvRow {
  std::vector<std::string> cells;
  std::string row;
};
std::vector<CsvRow> csv_rows(const std::string& text);
// A cell as written: unchanged unless it holds ',', '"' or a line break, then quoted with
// inner quotes doubled.
std::string csv_cell(const std::string& value);

}  // namespace pace
