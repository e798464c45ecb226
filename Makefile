# mgps top level. `make demo` and `make test` each do every set-up step themselves:
# Debian packages (scripts/install-deps.sh), CMake configure (Release), build, then their job.
BUILD ?= build
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
MGPS := $(abspath $(BUILD))/mgps

.PHONY: all deps configure build test test-fast test-asan demo clean help paper-table1 paper-table2 robustness \
        robustness-hard simulate-path simulate-path-hard

all: build

help:
	@echo "make demo   - install deps, build, generate + process the synthetic demo capture"
	@echo "make test   - install deps, build, run every test (ctest)"
	@echo "make test-fast - build, run the tests labelled fast (under a minute; ctest -L fast)"
	@echo "make test-asan - the hostile-input tests under AddressSanitizer + UBSan, in $(ASAN_BUILD)/"
	@echo "make build  - configure and build into $(BUILD)/"
	@echo "make paper-table1 | paper-table2 | robustness | robustness-hard - the paper's experiments (docs/evaluation.md)"
	@echo "make simulate-path | simulate-path-hard - the path-following robot on mgps fixes (docs/tracking.md)"

deps:
	bash scripts/install-deps.sh

configure: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release

build: configure
	cmake --build $(BUILD) -j $(JOBS)

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

# The tests labelled fast (CMakeLists.txt MGPS_SLOW_TESTS_*): the ones to run after each change.
test-fast: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) -L fast

# The hostile-input tests (readers of every format, the mutation harness, devices and FIFOs,
# bad frames in a batch, the features cache) built with AddressSanitizer and
# UndefinedBehaviorSanitizer in their own folder; any report fails the run. The test binaries
# run the mgps program of the same build (also sanitized), so the whole project is built there.
# Not part of `make test` (docs/usage.md#testing).
ASAN_BUILD ?= build-asan
ASAN_FLAGS := -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer
ASAN_ENV := ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ASAN_CORE := Hostile.*:TempDir.*:Outputs.*
ASAN_DATASETS := CaptureFiles.*
ASAN_MAPPING := FeatureCache.*
ASAN_DATABASE := Mutations.*:DatabaseFiles.*:Batch.*

test-asan: deps
	cmake -S . -B $(ASAN_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS="$(ASAN_FLAGS)" \
	  -DCMAKE_EXE_LINKER_FLAGS="$(ASAN_FLAGS)"
	cmake --build $(ASAN_BUILD) -j $(JOBS) --target core_tests datasets_tests mapping_tests database_tests
	$(ASAN_ENV) $(ASAN_BUILD)/core_tests --gtest_filter='$(ASAN_CORE)'
	$(ASAN_ENV) $(ASAN_BUILD)/datasets_tests --gtest_filter='$(ASAN_DATASETS)'
	$(ASAN_ENV) $(ASAN_BUILD)/mapping_tests --gtest_filter='$(ASAN_MAPPING)'
	$(ASAN_ENV) $(ASAN_BUILD)/database_tests --gtest_filter='$(ASAN_DATABASE)'

demo: build
	$(MAKE) -f scripts/pipeline.mk MGPS=$(MGPS) all

# The paper's experiments (docs/evaluation.md); pass AREA=, TEST_FRAMES=, POSES=truth to scale.
paper-table1 paper-table2 robustness robustness-hard simulate-path simulate-path-hard: build
	$(MAKE) -f scripts/experiments.mk MGPS=$(MGPS) $@

clean:
	rm -rf $(BUILD)
