// Read throughput of the HDF5 episode store, in frames per second:
//   state-only episodes (actions, state, proprio, phase, progress), and
//   episodes with one 128x128 RGB stream (chunked, deflated), read with and without images.
// Run: build/bench/data/bench_episode_store --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <filesystem>

#include "core/child_process.h"
#include "data/episode_store.h"
#include "data/hdf5_guard.h"
#include "support/synthetic_episode.h"

namespace {

constexpr int kEpisodes = 8;
constexpr int64_t kFrames = 300;

std::string make_store(const std::string& name, int64_t image_size) {
  auto path = (pace::testing_support::scratch_dir("bench_store") / name).string();
  if (std::filesystem::exists(path)) return path;
  pace::EpisodeWriter writer = pace::EpisodeWriter::create(path);
  for (int i = 0; i < kEpisodes; ++i) writer.add(pace::testing_support::make_episode(kFrames, i, true, image_size));
  writer.commit();
  return path;
}

void read_all(benchmark::State& state, const std::string& path, bool images) {
  pace::EpisodeReader reader(path);
  pace::ReadOptions options;
  options.images = images;
  int64_t frames = 0;
  for (auto _ : state) {
    for (const auto& info : reader.episodes()) {
      pace::Episode e = reader.read(info.name, options);
      benchmark::DoNotOptimize(e.actions.values.data());
      frames += e.length();
    }
  }
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
}

void BM_ReadStateOnly(benchmark::State& state) { read_all(state, make_store("state.h5", 0), true); }
void BM_ReadImages128(benchmark::State& state) { read_all(state, make_store("img128.h5", 128), true); }
void BM_ReadImages128SkippingImages(benchmark::State& state) { read_all(state, make_store("img128.h5", 128), false); }
void BM_OpenAndListMetadata(benchmark::State& state) {
  const std::string path = make_store("img128.h5", 128);
  for (auto _ : state) {
    pace::EpisodeReader reader(path);
    benchmark::DoNotOptimize(reader.episodes().size());
  }
}

// The first open of a file in a process: the contained metadata walk in a forked child
// (hdf5_guard.h) before the index is read. Later opens of the same file skip it (above).
void BM_OpenAndListMetadataFirstTime(benchmark::State& state) {
  const std::string path = make_store("img128.h5", 128);
  for (auto _ : state) {
    pace::hdf5::forget_checked_files();
    pace::EpisodeReader reader(path);
    benchmark::DoNotOptimize(reader.episodes().size());
  }
}

// The two parts of that first open's cost, apart: the walk in this process (what the child
// does), and a child that does nothing (fork, the child's set-up, exit, wait).
void BM_MetadataWalkInThisProcess(benchmark::State& state) {
  const std::string path = make_store("img128.h5", 128);
  for (auto _ : state) pace::hdf5::walk_file_metadata(path);
}
void BM_EmptyChildProcess(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(pace::run_in_child([] {}, {}).status);
}

void BM_WriteImages128(benchmark::State& state) {
  auto dir = pace::testing_support::scratch_dir("bench_store_write");
  pace::Episode e = pace::testing_support::make_episode(kFrames, 1, true, 128);
  int64_t frames = 0;
  for (auto _ : state) {
    pace::EpisodeWriter writer = pace::EpisodeWriter::create((dir / "w.h5").string());
    writer.add(e);
    writer.commit();
    frames += kFrames;
  }
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(BM_ReadStateOnly)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReadImages128)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ReadImages128SkippingImages)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_OpenAndListMetadata)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_OpenAndListMetadataFirstTime)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_MetadataWalkInThisProcess)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_EmptyChildProcess)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WriteImages128)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
