// gnuplot PNGs: see plots.h.
#include "eval/plots.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"

namespace fs = std::filesystem;

namespace pace::plots {

namespace {

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

// Runs the script with gnuplot; the picture goes to a temporary name first.
bool render(const std::string& png_path, const std::string& script_body, const std::string& data) {
  if (!gnuplot_available()) return false;
  AtomicFile png(png_path);
  AtomicFile data_file(png_path + ".dat");
  AtomicFile script_file(png_path + ".gp");
  {
    std::ofstream d(data_file.temp_path());
    d << data;
  }
  std::ostringstream s;
  s << "set terminal pngcairo size 900,540 noenhanced\n"
    << "set output " << quote(png.temp_path()) << "\n"
    << "datafile = " << quote(data_file.temp_path()) << "\n"
    << script_body;
  {
    std::ofstream f(script_file.temp_path());
    f << s.str();
  }
  const std::string cmd = "gnuplot " + quote(script_file.temp_path()) + " > /dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0 || !fs::exists(png.temp_path()) || fs::file_size(png.temp_path()) == 0) {
    throw Error("gnuplot failed to draw the picture", {png_path, "", ""});
  }
  png.commit();
  return true;  // the data and script temporaries are removed by their destructors
}

std::string fmt(double v) {
  if (!std::isfinite(v)) return "NaN";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

}  // namespace

bool gnuplot_available() {
  static const bool ok = std::system("gnuplot --version > /dev/null 2>&1") == 0;
  return ok;
}

bool line_plot(const std::string& png_path, const std::string& title, const std::string& xlabel,
               const std::string& ylabel, const std::vector<Series>& series) {
  std::ostringstream data, body;
  for (size_t i = 0; i < series.size(); ++i) {
    if (i) data << "\n\n";  // gnuplot data blocks, addressed by `index`
    for (size_t k = 0; k < series[i].x.size(); ++k) data << fmt(series[i].x[k]) << ' ' << fmt(series[i].y[k]) << '\n';
  }
  body << "set title " << quote(title) << "\nset xlabel " << quote(xlabel) << "\nset ylabel " << quote(ylabel)
       << "\nset key outside right\nset grid\nplot ";
  for (size_t i = 0; i < series.size(); ++i) {
    body << (i ? ", " : "") << "datafile index " << i << " using 1:2 with " << series[i].style << " lw 2 title "
         << quote(series[i].title);
  }
  body << "\n";
  return render(png_path, body.str(), data.str());
}

bool bar_plot(const std::string& png_path, const std::string& title, const std::string& ylabel,
              const std::vector<std::string>& categories, const std::vector<std::string>& series_names,
              const std::vector<std::vector<double>>& values) {
  std::ostringstream data, body;
  for (size_t c = 0; c < categories.size(); ++c) {
    data << quote(categories[c]);
    for (size_t s = 0; s < series_names.size(); ++s) data << ' ' << fmt(values[s][c]);
    data << '\n';
  }
  body << "set title " << quote(title) << "\nset ylabel " << quote(ylabel)
       << "\nset style data histogram\nset style histogram cluster gap 1\nset style fill solid 0.8 border -1\n"
       << "set boxwidth 0.9\nset xtics rotate by -30\nset key outside right\nset yrange [0:*]\nset grid ytics\nplot ";
  for (size_t s = 0; s < series_names.size(); ++s) {
    body << (s ? ", " : "") << "datafile using " << (s + 2) << (s == 0 ? ":xtic(1)" : "") << " title "
         << quote(series_names[s]);
  }
  body << "\n";
  return render(png_path, body.str(), data.str());
}

}  // namespace pace::plots
