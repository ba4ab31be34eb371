#pragma once
// A small file in the layout of LIBERO's scripts/create_dataset.py (one file per task): data
// attrs problem_info / env_args / bddl_file_name, demos with obs/{agentview_rgb,
// eye_in_hand_rgb, gripper_states, joint_states, ee_states}, actions, states, rewards, dones.
// The end effector moves through `phases` straight segments of equal length, so the phases
// are visible in the low-dimensional observations too.
#include <H5Cpp.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "data/hdf5_io.h"

namespace pace::testing_support {

inline void write_double_matrix(H5::Group& g, const std::string& name, int64_t rows, int64_t cols,
                                const std::vector<double>& values) {
  hsize_t dims[2] = {static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)};
  H5::DataSet ds = g.createDataSet(name, H5::PredType::NATIVE_DOUBLE, H5::DataSpace(2, dims));
  ds.write(values.data(), H5::PredType::NATIVE_DOUBLE);
}

// demo_d has `base_length + d` frames.
inline void write_libero_demo_file(const std::string& path, const std::string& task_file_stem,
                                   const std::string& instruction, int demos, int64_t base_length, int phases) {
  H5::H5File file(path, H5F_ACC_TRUNC);
  H5::Group data = file.createGroup("data");
  hdf5::write_string_attr(data, "problem_info", nlohmann::json{{"language_instruction", instruction}}.dump());
  hdf5::write_string_attr(data, "env_args", R"({"env_name": "Libero_Kitchen_Tabletop_Manipulation"})");
  hdf5::write_string_attr(data, "bddl_file_name", "libero/bddl_files/libero_10/" + task_file_stem + ".bddl");
  hdf5::write_int_attr(data, "num_demos", demos);
  for (int d = 0; d < demos; ++d) {
    const int64_t T = base_length + d;
    H5::Group demo = data.createGroup("demo_" + std::to_string(d));
    hdf5::write_int_attr(demo, "num_samples", T);
    H5::Group obs = demo.createGroup("obs");
    std::vector<double> ee(static_cast<size_t>(T * 6)), gripper(static_cast<size_t>(T * 2)),
        joints(static_cast<size_t>(T * 7)), actions(static_cast<size_t>(T * 7)), states(static_cast<size_t>(T * 9));
    std::vector<uint8_t> images(static_cast<size_t>(T * 8 * 8 * 3));
    for (int64_t t = 0; t < T; ++t) {
      const double u = static_cast<double>(t) / static_cast<double>(T) * phases;  // phase index + progress
      const int64_t k = static_cast<int64_t>(u);
      for (int j = 0; j < 6; ++j) ee[static_cast<size_t>(t * 6 + j)] = (j == 0 ? u : 0.1 * j) + 0.01 * d;
      for (int j = 0; j < 2; ++j) gripper[static_cast<size_t>(t * 2 + j)] = (k % 2 == 1) ? 0.01 : 0.04;
      for (int j = 0; j < 7; ++j) joints[static_cast<size_t>(t * 7 + j)] = std::sin(0.1 * t + j);
      for (int j = 0; j < 7; ++j)
        actions[static_cast<size_t>(t * 7 + j)] = j == 0 ? 0.5 : (j == 6 ? (k % 2 ? 1 : -1) : 0);
      for (int j = 0; j < 9; ++j) states[static_cast<size_t>(t * 9 + j)] = 0.0;
    }
    for (size_t i = 0; i < images.size(); ++i) images[i] = static_cast<uint8_t>((i * 7 + static_cast<size_t>(d)) % 256);
    write_double_matrix(obs, "ee_states", T, 6, ee);
    write_double_matrix(obs, "gripper_states", T, 2, gripper);
    write_double_matrix(obs, "joint_states", T, 7, joints);
    for (const char* camera : {"agentview_rgb", "eye_in_hand_rgb"}) {
      hsize_t dims[4] = {static_cast<hsize_t>(T), 8, 8, 3};
      H5::DataSet ds = obs.createDataSet(camera, H5::PredType::NATIVE_UINT8, H5::DataSpace(4, dims));
      ds.write(images.data(), H5::PredType::NATIVE_UINT8);
    }
    write_double_matrix(demo, "actions", T, 7, actions);
    write_double_matrix(demo, "states", T, 9, states);
    std::vector<uint8_t> dones(static_cast<size_t>(T), 0), rewards(static_cast<size_t>(T), 0);
    dones.back() = 1;
    rewards.back() = 1;
    hdf5::write_u8_vector(demo, "dones", dones);
    hdf5::write_u8_vector(demo, "rewards", rewards);
  }
}

}  // namespace pace::testing_support
