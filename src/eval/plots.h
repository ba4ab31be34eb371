#pragma once
// PNG pictures through gnuplot (Debian's gnuplot-nox, pngcairo or png terminal): the data and
// the script go to files, gnuplot writes to a temporary name that is renamed when complete.
// Torch-free.
#include <cstdint>
#include <string>
#include <vector>

namespace pace::plots {

struct Series {
  std::string title;
  std::vector<double> x, y;
  std::string style = "lines";  // gnuplot "with" style
};

// True when `gnuplot` runs.
bool gnuplot_available();

// A line plot of several series. Returns false (and writes nothing) without gnuplot; a
// gnuplot failure is a pace::Error naming the picture.
bool line_plot(const std::string& png_path, const std::string& title, const std::string& xlabel,
               const std::string& ylabel, const std::vector<Series>& series);

// The paper's Fig. 1 for one episode: the eq (2) target y_t, the base critic's C_raw and the
// corrected C_hat along the frames (return units), with a dashed vertical line where the
// privileged phase changes (phase[t] != phase[t-1], both known). Vectors of one length, or a
// pace::Error naming the picture; false without gnuplot.
bool remaining_cost_plot(const std::string& png_path, const std::string& title, const std::vector<double>& target,
                         const std::vector<double>& cost_raw, const std::vector<double>& cost_hat,
                         const std::vector<int16_t>& phase);

// Panels of line or point plots in one picture, side by side in rows of up to `columns`.
struct Panel {
  std::string title, xlabel, ylabel;
  std::vector<Series> series;
};
bool panel_plot(const std::string& png_path, const std::string& title, const std::vector<Panel>& panels,
                int columns = 2);

// Grouped bars: one group per category, one bar per series (values[s][category]).
bool bar_plot(const std::string& png_path, const std::string& title, const std::string& ylabel,
              const std::vector<std::string>& categories, const std::vector<std::string>& series_names,
              const std::vector<std::vector<double>>& values);

}  // namespace pace::plots
