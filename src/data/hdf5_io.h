#pragma once
// Small typed helpers over HDF5's C++ API, shared by the episode store, the labels store
// and the importers. Every failure becomes a pace::Error naming file, group and key.
#include <H5Cpp.h>

#include <optional>
#include <string>
#include <vector>

#include "data/nd_array.h"

namespace pace::hdf5 {

// Silences HDF5's own error-stack printing (we report errors ourselves). Idempotent.
void quiet();
// Opens an existing HDF5 file read-only; a missing, truncated or non-HDF5 file is an error.
H5::H5File open_read(const std::string& path);
// Files we write go through hdf5_write_driver.h: a failed write (a full disk) is recorded in
// `failure` (which must outlive the file) instead of breaking the library; check it after
// writing and after closing.
struct WriteFailure;
H5::H5File create_truncate(const std::string& path, WriteFailure* failure);
H5::H5File open_read_write(const std::string& path, WriteFailure* failure);

bool has_child(const H5::Group& group, const std::string& name);
std::vector<std::string> child_names(const H5::Group& group);

// Attributes. `where` names the object in error messages, e.g. "data/demo_3".
bool has_attr(const H5::H5Object& object, const std::string& name);
std::optional<int64_t> read_int_attr(const H5::H5Object& object, const std::string& name);
std::optional<double> read_double_attr(const H5::H5Object& object, const std::string& name);
std::optional<std::string> read_string_attr(const H5::H5Object& object, const std::string& name);
void write_int_attr(H5::H5Object& object, const std::string& name, int64_t value);
void write_double_attr(H5::H5Object& object, const std::string& name, double value);
void write_string_attr(H5::H5Object& object, const std::string& name, const std::string& value);

// Dataset headers and data.
std::vector<int64_t> dataset_shape(const H5::DataSet& dataset);
H5T_class_t dataset_class(const H5::DataSet& dataset);
NdArray<float> read_float_array(const H5::Group& group, const std::string& name);
NdArray<uint8_t> read_u8_array(const H5::Group& group, const std::string& name);
std::vector<int16_t> read_i16_vector(const H5::Group& group, const std::string& name);
std::vector<float> read_float_vector(const H5::Group& group, const std::string& name);

// `chunk_rows` > 0 stores the array in chunks of that many frames, deflated at `level`.
void write_float_array(H5::Group& group, const std::string& name, const NdArray<float>& array,
                       int64_t chunk_rows = 0, int level = 0);
void write_u8_array(H5::Group& group, const std::string& name, const NdArray<uint8_t>& array,
                    int64_t chunk_rows, int level);
void write_i16_vector(H5::Group& group, const std::string& name, const std::vector<int16_t>& v);
void write_float_vector(H5::Group& group, const std::string& name, const std::vector<float>& v);
void write_u8_vector(H5::Group& group, const std::string& name, const std::vector<uint8_t>& v);

// A 1-D dataset of fixed-length byte strings, as robomimic writes mask/<key>.
void write_string_list(H5::Group& group, const std::string& name, const std::vector<std::string>& v);
std::vector<std::string> read_string_list(const H5::Group& group, const std::string& name);

}  // namespace pace::hdf5
