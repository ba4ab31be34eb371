// gnuplot PNGs: see plots.h.
#include "eval/plots.h"

#include <algorithm>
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
bool render(const std::string& png_path, const std::string& script_body, const std::string& data, int width = 900,
            int height = 540) {
  if (!gnuplot_available()) return false;
  AtomicFile png(png_path);
  AtomicFile data_file(png_path + ".dat");
  AtomicFile script_file(png_path + ".gp");
  {
    std::ofstream d(data_file.temp_path());
    d << data;
  }
  std::ostringstream s;
  s << "set terminal pngcairo size " << width << "," << height << " noenhanced\n"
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

// The data blocks of `series` (addressed by `index`, from `first`) and their plot command.
std::string plot_series(const std::vector<Series>& series, size_t first, std::ostringstream& data) {
  std::ostringstream plot;
  plot << "plot ";
  for (size_t i = 0; i < series.size(); ++i) {
    if (first + i) data << "\n\n";  // gnuplot data blocks, addressed by `index`
    for (size_t k = 0; k < series[i].x.size(); ++k) data << fmt(series[i].x[k]) << ' ' << fmt(series[i].y[k]) << '\n';
    plot << (i ? ", " : "") << "datafile index " << first + i << " using 1:2 with " << series[i].style
         << " lw 2 title " << quote(series[i].title);
  }
  return plot.str() + "\n";
}

}  // namespace

bool gnuplot_available() {
  static const bool ok = std::system("gnuplot --version > /dev/null 2>&1") == 0;
  return ok;
}

bool line_plot(const std::string& png_path, const std::string& title, const std::string& xlabel,
               const std::string& ylabel, const std::vector<Series>& series) {
  std::ostringstream data, body;
  body << "set title " << quote(title) << "\nset xlabel " << quote(xlabel) << "\nset ylabel " << quote(ylabel)
       << "\nset key outside right\nset grid\n"
       << plot_series(series, 0, data);
  return render(png_path, body.str(), data.str());
}

bool panel_plot(const std::string& png_path, const std::string& title, const std::vector<Panel>& panels,
                int columns) {
  if (panels.empty()) throw Error("a panel plot needs at least one panel", {png_path, "", ""});
  const int cols = std::max(1, std::min(columns, static_cast<int>(panels.size())));
  const int rows = (static_cast<int>(panels.size()) + cols - 1) / cols;
  std::ostringstream data, body;
  body << "set multiplot layout " << rows << "," << cols << " title " << quote(title) << "\n"
       << "set key bottom right\nset grid\n";
  size_t first = 0;
  for (const Panel& p : panels) {
    body << "set title " << quote(p.title) << "\nset xlabel " << quote(p.xlabel) << "\nset ylabel "
         << quote(p.ylabel) << "\n"
         << plot_series(p.series, first, data);
    first += p.series.size();
  }
  body << "unset multiplot\n";
  return render(png_path, body.str(), data.str(), 520 * cols, 400 * rows + 40);
}

bool remaining_cost_plot(const std::string& png_path, const std::string& title, const std::vector<double>& target,
                         const std::vector<double>& cost_raw, const std::vector<double>& cost_hat,
                         const std::vector<int16_t>& phase) {
  const size_t n = target.size();
  if (n == 0 || cost_raw.size() != n || cost_hat.size() != n || phase.size() != n) {
    throw Error("remaining-cost plot: target, C_raw, C_hat and phase need one value per frame", {png_path, "", ""});
  }
  std::ostringstream data, body;
  for (size_t t = 0; t < n; ++t) {
    data << t << ' ' << fmt(target[t]) << ' ' << fmt(cost_raw[t]) << ' ' << fmt(cost_hat[t]) << '\n';
  }
  body << "set title " << quote(title) << "\nset xlabel \"frame t\"\nset ylabel \"remaining cost (steps)\"\n"
       << "set key outside right\nset grid\nset xrange [0:" << (n > 1 ? n - 1 : 1) << "]\n";
  // Phase boundaries: the transition lies between frame t-1 and frame t.
  for (size_t t = 1; t < n; ++t) {
    if (phase[t] >= 0 && phase[t - 1] >= 0 && phase[t] != phase[t - 1]) {
      body << "set arrow from " << (static_cast<double>(t) - 0.5) << ", graph 0 to " << (static_cast<double>(t) - 0.5)
           << ", graph 1 nohead dashtype 2 linecolor rgb \"#808080\"\n";
    }
  }
  body << "plot datafile using 1:2 with lines lw 2 title \"target y_t\", "
       << "datafile using 1:3 with lines lw 2 title \"raw C_raw\", "
       << "datafile using 1:4 with lines lw 2 title \"corrected C_hat\", "
       << "NaN with lines dashtype 2 linecolor rgb \"#808080\" title \"phase boundary\"\n";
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
