# The mgps pipeline as file dependencies: each target is a stage's output, so `make -j` reruns
# only what changed and a rerun after an interruption picks up where it stopped. `make demo`
# calls it with the defaults; usable directly:
#   make -f scripts/pipeline.mk MGPS=build/mgps TEXTURE=granite AREA=0.5x0.5 OUT=demo/granite
#
# synth (database, test) -> features -> match -> loops -> optimize -> link (poses.csv) -> mosaic
#   -> build-db (RUN/map.mgpsdb) -> locate (RUN/results.csv) -> eval -> report
# RUN = OUT/run-DIMS[-VARIANT]; REGIONS=4 cuts the map into regions optimized as parallel jobs.
MGPS ?= build/mgps
TEXTURE ?= asphalt
AREA ?= 1.0x1.0
SEED ?= 7
# Paper scale: 1280x1024 frames at 0.16 mm per pixel.
WIDTH ?= 1280
HEIGHT ?= 1024
TEST_FRAMES ?= 100
# Extra flags of the test session (e.g. --occluded-fraction 0.3 --motion-blur-px 8).
TEST_FLAGS ?=
# Extra flags of build-db and locate (e.g. the fast profile of docs/database.md:
# DB_FLAGS="--no-reuse-features --first-octave 0 --max-features 400 --keypoint-grid 4 --sampling persistent"
# LOCATE_FLAGS="--search-leaves 32 --kdtree-leaf-size 32 --deblur-nsr 0.15 --deblur-directions 8" VARIANT=fast).
DB_FLAGS ?=
LOCATE_FLAGS ?=
THREADS ?= 0
# Descriptor dimensions of the database (8 or 16).
DIMS ?= 16
# Map poses for the database: "mapped" (this pipeline's poses.csv) or "truth" (synthetic truth).
POSES ?= mapped
# PCA basis (empty = the universal basis shipped with mgps).
BASIS ?=
# Free text recorded with the evaluation (experiment variable).
VARIANT ?=
OUT ?= demo/$(TEXTURE)
# Name of the test session folder (several sessions can share one map).
TEST_NAME ?= test
# SHARED_MAP=1: the captures' features and the map are made already and other jobs use them at
# the same time (scripts/experiments.mk runs its cells in parallel on one map): the features
# stages run only when their output is missing or older than the capture, never to check.
SHARED_MAP ?=
CHECK_FEATURES := $(if $(filter 1,$(SHARED_MAP)),,FORCE)

DATABASE := $(OUT)/database
TEST := $(OUT)/$(TEST_NAME)
WORK := $(OUT)/work
TEST_WORK := $(OUT)/$(TEST_NAME)-work
empty :=
space := $(empty) $(empty)
# One folder per run (dims and variant): its database, results, evaluation and report.
RUN := $(OUT)/run-$(DIMS)$(if $(VARIANT),-$(subst $(space),_,$(strip $(VARIANT))))
DB := $(RUN)/map.mgpsdb
SYNTH_FLAGS := --texture $(TEXTURE) --area $(AREA) --seed $(SEED) --width $(WIDTH) \
               --height $(HEIGHT) --threads $(THREADS)
POSES_FLAG := $(if $(filter truth,$(POSES)),--poses truth,)
BASIS_FLAG := $(if $(BASIS),--basis $(BASIS),)
MAP_DEPS := $(if $(filter truth,$(POSES)),$(WORK)/features/settings.txt,$(WORK)/poses.csv)

.PHONY: all capture features map-inputs database locate eval report
all: report
	@echo
	@echo "mgps pipeline outputs ($(TEXTURE), $(AREA) m, seed $(SEED), $(DIMS) dims, $(POSES) poses):"
	@echo "  database capture : $(DATABASE)/ (frames/, capture.json, frames.csv with ground truth)"
	@echo "  test session     : $(TEST)/ (another day: other path, exposure, wear, leaves)"
	@echo "  features         : $(WORK)/features/, $(TEST_WORK)/features/"
	@echo "  map              : $(WORK)/poses.csv, mosaic $(WORK)/mosaic/preview.png and mosaic.tif"
	@echo "                     (the map's poses are $(POSES); docs/mapping.md)"
	@echo "  database         : $(DB)"
	@echo "  localization     : $(RUN)/results.csv"
	@echo "  report           : $(RUN)/report/report.html  <- open this"

capture: $(DATABASE)/frames.csv $(TEST)/frames.csv
features: $(WORK)/features/settings.txt $(TEST_WORK)/features/settings.txt
# What every database of the map needs: the map capture's features and, unless POSES=truth, the
# mapped poses.csv (experiments.mk makes it once before cells that share the map).
map-inputs: $(MAP_DEPS)
database: $(DB)
locate: $(RUN)/results.csv
eval: $(RUN)/eval/eval.json
report: $(RUN)/report/report.html

$(DATABASE)/frames.csv:
	$(MGPS) synth $(SYNTH_FLAGS) --session database --out $(DATABASE)

$(TEST)/frames.csv:
	$(MGPS) synth $(SYNTH_FLAGS) --session test --test-frames $(TEST_FRAMES) $(TEST_FLAGS) --out $(TEST)

# Always asked (FORCE, unless SHARED_MAP=1): the stage itself skips up-to-date frames and rewrites settings.txt only
# when it extracted something or the SIFT settings changed, so a rerun after a settings change
# (a new mgps with other defaults) redoes exactly what is stale.
$(WORK)/features/settings.txt: $(DATABASE)/frames.csv $(CHECK_FEATURES)
	$(MGPS) features --capture $(DATABASE) --work $(WORK) --threads $(THREADS)

$(TEST_WORK)/features/settings.txt: $(TEST)/frames.csv $(CHECK_FEATURES)
	$(MGPS) features --capture $(TEST) --work $(TEST_WORK) --threads $(THREADS)

# Mapping and stitching (match, loops, optimize per region, link, mosaic): scripts/mapping.mk.
CAPTURE := $(DATABASE)
MAP_THREADS := $(THREADS)
include $(dir $(lastword $(MAKEFILE_LIST)))mapping.mk

$(DB): $(MAP_DEPS)
	$(MGPS) build-db --capture $(DATABASE) --work $(WORK) $(POSES_FLAG) $(BASIS_FLAG) \
	  --dims $(DIMS) --out $@ $(DB_FLAGS)

# Exit 3: the results are written but some frames failed (unreadable or refused images; their
# rows say why and the evaluation counts them as not localized), so the pipeline goes on.
$(RUN)/results.csv: $(DB) $(TEST_WORK)/features/settings.txt
	$(MGPS) locate --db $(DB) --capture $(TEST) --out $@ \
	  --threads $(THREADS) --debug-dir $(RUN)/debug --debug-max 1 $(LOCATE_FLAGS) || test $$? -eq 3

$(RUN)/eval/eval.json: $(RUN)/results.csv $(DB)
	$(MGPS) eval --results $< --capture $(DATABASE) --work $(WORK) $(POSES_FLAG) \
	  --test-capture $(TEST) --test-work $(TEST_WORK) --out $(RUN)/eval --db $(DB) \
	  --label $(TEXTURE) --variant "$(VARIANT)" --threads $(THREADS)

$(RUN)/report/report.html: $(RUN)/eval/eval.json $(if $(filter mapped,$(POSES)),$(WORK)/mosaic/mosaic.tif)
	$(MGPS) report --eval $(RUN)/eval --out $(RUN)/report \
	  --heatmap "$$(ls $(RUN)/debug/*.png 2>/dev/null | head -n 1)" \
	  --title "mgps $(TEXTURE), $(DIMS) dims$(if $(VARIANT), ($(VARIANT)))"

.PHONY: FORCE
FORCE:
