#pragma once
// A minimal PNG writer (8-bit RGB, one zlib stream), written atomically.
#include <cstdint>
#include <string>
#include <vector>

namespace pace::sim {

// rgb: width*height*3 bytes, row 0 at the top.
std::vector<uint8_t> encode_png(int width, int height, const std::vector<uint8_t>& rgb);
void write_png(const std::string& path, int width, int height, const std::vector<uint8_t>& rgb);

}  // namespace pace::sim
