# mgps top level. `make demo` and `make test` each do every set-up step themselves:
# Debian packages (scripts/install-deps.sh), CMake configure (Release), build, then their job.
BUILD ?= build
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
MGPS := $(abspath $(BUILD))/mgps

.PHONY: all deps configure build test demo clean help

all: build

help:
	@echo "make demo   - install deps, build, generate + process the synthetic demo capture"
	@echo "make test   - install deps, build, run every test (ctest)"
	@echo "make build  - configure and build into $(BUILD)/"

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

clean:
	rm -rf $(BUILD)
