# The mgps pipeline as file dependencies: each target is a stage's output, so `make -j` reruns
# only what changed. Called by `make demo`; usable directly:
#   make -f scripts/pipeline.mk MGPS=build/mgps TEXTURE=granite OUT=demo/granite
MGPS ?= build/mgps
TEXTURE ?= asphalt
AREA ?= 1.0x1.0
SEED ?= 7
# Paper scale: 1280x1024 frames at 0.16 mm per pixel.
WIDTH ?= 1280
HEIGHT ?= 1024
TEST_FRAMES ?= 100
THREADS ?= 0
OUT ?= demo/$(TEXTURE)

DATABASE := $(OUT)/database
TEST := $(OUT)/test
WORK := $(OUT)/work
TEST_WORK := $(OUT)/test-work
SYNTH_FLAGS := --texture $(TEXTURE) --area $(AREA) --seed $(SEED) --width $(WIDTH) \
               --height $(HEIGHT) --threads $(THREADS)

.PHONY: all capture features
all: features
	@echo
	@echo "mgps demo outputs ($(TEXTURE), $(AREA) m, seed $(SEED)):"
	@echo "  database capture : $(DATABASE)/ (frames/, capture.json, frames.csv with ground truth)"
	@echo "  test session     : $(TEST)/ (another day: other path, exposure, wear, leaves)"
	@echo "  features         : $(WORK)/features/ and $(TEST_WORK)/features/ (*.feat)"
	@echo "  look at          : $(DATABASE)/frames/frame000000.png, $(TEST)/frames/frame000000.png"

capture: $(DATABASE)/frames.csv $(TEST)/frames.csv
features: $(WORK)/features/settings.txt $(TEST_WORK)/features/settings.txt

$(DATABASE)/frames.csv: $(MGPS)
	$(MGPS) synth $(SYNTH_FLAGS) --session database --out $(DATABASE)

$(TEST)/frames.csv: $(MGPS)
	$(MGPS) synth $(SYNTH_FLAGS) --session test --test-frames $(TEST_FRAMES) --out $(TEST)

$(WORK)/features/settings.txt: $(DATABASE)/frames.csv
	$(MGPS) features --capture $(DATABASE) --work $(WORK) --threads $(THREADS)

$(TEST_WORK)/features/settings.txt: $(TEST)/frames.csv
	$(MGPS) features --capture $(TEST) --work $(TEST_WORK) --threads $(THREADS)
