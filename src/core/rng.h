#pragma once
// Seeded random numbers. No global generator: every consumer gets a Rng built from an
// explicit seed, and sub-streams are derived with split() so that adding a consumer does
// not shift the numbers another one sees.
#include <cstdint>
#include <random>
#include <vector>

namespace pace {

class Rng {
 public:
  explicit Rng(uint64_t seed) : seed_(seed), engine_(mix(seed)) {}

  uint64_t seed() const { return seed_; }
  // A child generator whose stream depends only on (this seed, stream id).
  Rng split(uint64_t stream_id) const { return Rng(mix(seed_ ^ mix(stream_id + 0x9e3779b97f4a7c15ULL))); }

  double uniform(double lo = 0.0, double hi = 1.0) {
    return lo + (hi - lo) * std::uniform_real_distribution<double>(0.0, 1.0)(engine_);
  }
  double normal(double mean = 0.0, double stddev = 1.0) {
    return std::normal_distribution<double>(mean, stddev)(engine_);
  }
  // Uniform integer in [lo, hi].
  int64_t integer(int64_t lo, int64_t hi) {
    return std::uniform_int_distribution<int64_t>(lo, hi)(engine_);
  }
  bool bernoulli(double p) { return uniform() < p; }
  template <class T>
  void shuffle(std::vector<T>& values) {
    // Fisher-Yates with our own draws: std::shuffle's algorithm is implementation-defined.
    for (size_t i = values.size(); i > 1; --i) {
      size_t j = static_cast<size_t>(integer(0, static_cast<int64_t>(i) - 1));
      std::swap(values[i - 1], values[j]);
    }
  }
  std::mt19937_64& engine() { return engine_; }

  // SplitMix64 finaliser: decorrelates nearby seeds.
  static uint64_t mix(uint64_t x) {
    x += 0x9e3779b97f4a7c15ULL;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
  }

 private:
  uint64_t seed_;
  std::mt19937_64 engine_;
};

}  // namespace pace
