# Two commands matter: `make demo` and `make test`. Both install what is missing first.
BUILD_DIR ?= build
JOBS ?= 2
CMAKE_FLAGS ?= -DCMAKE_BUILD_TYPE=Release

.PHONY: all deps configure build build-cli test demo bench fuzz fuzz-ci format clean

all: build

deps:
	bash scripts/install-deps

configure: deps
	cmake -S . -B $(BUILD_DIR) $(CMAKE_FLAGS)

build: configure
	cmake --build $(BUILD_DIR) -j$(JOBS)

# Only the `pace` program (target pace_cli): what the demo runs, without the test suite and
# the benchmarks, which are most of a fresh build.
build-cli: configure
	cmake --build $(BUILD_DIR) -j$(JOBS) --target pace_cli

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j$(JOBS)

demo: build-cli
	$(BUILD_DIR)/pace demo

# Every bench/*/bench_* program, each benchmark measured for BENCH_MIN_TIME seconds: under 5
# minutes in all on the 2-core machine (README "Benchmarks" has the measured total).
BENCH_MIN_TIME ?= 0.2
bench: build
	@for b in $(BUILD_DIR)/bench/*/bench_*; do echo "== $$b"; $$b --benchmark_min_time=$(BENCH_MIN_TIME) --benchmark_counters_tabular=true; done

# libFuzzer harnesses (clang; build-fuzz/): `make fuzz-ci` is CI's bounded campaign (300 inputs
# per harness, under 2 minutes), `make fuzz FUZZ_SECONDS=3600` a long one.
FUZZ_SECONDS ?= 600
fuzz-ci: deps
	bash fuzz/run_campaign.sh 300 25

fuzz: deps
	bash fuzz/run_campaign.sh -1 $(FUZZ_SECONDS)

# clang-format (Google base, 120 columns: .clang-format) over the C++ sources, in place.
CLANG_FORMAT ?= clang-format
format:
	@find src tests bench -name '*.cpp' -o -name '*.h' | xargs $(CLANG_FORMAT) -i --style=file

clean:
	rm -rf $(BUILD_DIR)
