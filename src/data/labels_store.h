#pragma once
// Per-frame labels kept apart from the episodes, in a file with the same demo names:
//   /data                attrs: label attributes (gamma, thresholds, ...), source_data
//   /data/demo_<i>       attrs: num_samples; 1-D datasets, e.g. cost_target, cost_hat,
//                        credit (float32), phase_pred, condition (int16)
// Written atomically (temporary name, then rename).
#include <map>
#include <string>
#include <vector>

namespace pace {

class EpisodeReader;

struct EpisodeLabels {
  std::map<std::string, std::vector<float>> floats;
  std::map<std::string, std::vector<int16_t>> ints;
  int64_t length() const;  // frames of the first column, 0 if none
};

struct LabelsFile {
  std::map<std::string, double> number_attrs;
  std::map<std::string, std::string> string_attrs;
  std::map<std::string, EpisodeLabels> episodes;  // keyed by demo name
};

void write_labels(const std::string& path, const LabelsFile& labels);
// The same columns keyed by where each episode was imported from, the layout of the user's
// own source files: attributes on the root, /<origin_file>/<origin_demo>/<column>, and on
// each demo group `pace_demo` (the store's name) and `num_samples`. An episode of `data`
// without an origin (not imported) is a pace::Error naming it.
void write_labels_by_origin(const std::string& path, const LabelsFile& labels, const EpisodeReader& data);
LabelsFile read_labels(const std::string& path);
// Every demo of the data must have labels of its exact length, and vice versa; otherwise a
// pace::Error naming the labels file, the demo and the column.
void check_labels_match(const LabelsFile& labels, const std::string& labels_path, const EpisodeReader& data);

}  // namespace pace
