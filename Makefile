# mgps top level. `make demo` and `make test` each do every set-up step themselves:
# Debian packages (scripts/install-deps.sh), CMake configure (Release), build, then their job.
BUILD ?= build
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
MGPS := $(abspath $(BUILD))/mgps

.PHONY: all deps configure build test demo clean help paper-table1 paper-table2 robustness robustness-hard

all: build

help:
	@echo "make demo   - install deps, build, generate + process the synthetic demo capture"
	@echo "make test   - install deps, build, run every test (ctest)"
	@echo "make build  - configure and build into $(BUILD)/"
	@echo "make paper-table1 | paper-table2 | robustness | robustness-hard - the paper's experiments (docs/evaluation.md)"

deps:
	bash scripts/install-deps.sh

configure: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release

build: configure
	cmake --build $(BUILD) -j $(JOBS)

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

demo: build
	$(MAKE) -f scripts/pipeline.mk MGPS=$(MGPS) all

# The paper's experiments (docs/evaluation.md); pass AREA=, TEST_FRAMES=, POSES=truth to scale.
paper-table1 paper-table2 robustness robustness-hard: build
	$(MAKE) -f scripts/experiments.mk MGPS=$(MGPS) $@

clean:
	rm -rf $(BUILD)
