# Make rules of the mapping and stitching stages (docs/mapping.md), on one capture and one work
# folder. Include from scripts/pipeline.mk, or run directly:
#   make -f scripts/mapping.mk MGPS=build/mgps CAPTURE=data/asphalt/database WORK=data/asphalt/work REGIONS=4 -j
# Needs $(WORK)/features/settings.txt (mgps features); every target is a stage's output, so
# `make -j` optimizes the regions as separate jobs and reruns only what changed.
#
# SCHEDULER=slurm maps on a Slurm cluster instead (docs/scale.md#mapping-on-a-slurm-cluster):
# `map` (or `link`) and `mosaic` submit the stages, features included, as job arrays with
# dependencies (scripts/slurm/map.sh) and wait for them:
#   make -f scripts/mapping.mk SCHEDULER=slurm MGPS=build/mgps CAPTURE=... WORK=... CHUNKS=64 REGIONS=16 map
# (features, match and loops as arrays of CHUNKS tasks, optimize of REGIONS, the mosaic of
# MOSAIC_CHUNKS, each followed by its merge task).
MAPPING_MK_DIR := $(dir $(lastword $(MAKEFILE_LIST)))
MGPS ?= build/mgps
CAPTURE ?= data/capture
WORK ?= data/work
# Regions the capture is cut into for mgps optimize (same number for every job and for link).
REGIONS ?= 1
# Threads per stage (0 = all); with -j, keep REGIONS x MAP_THREADS near the core count.
MAP_THREADS ?= 0
MATCH_FLAGS ?=
LOOPS_FLAGS ?=
OPTIMIZE_FLAGS ?=
LINK_FLAGS ?=
MOSAIC_FLAGS ?= --outlines --path --loop-edges
# Empty: run the stages here. slurm: submit them to Slurm (scripts/slurm/map.sh).
SCHEDULER ?=
# Slurm only: chunks of frames of features, match and loops, parts of the mosaic (bands of its
# rows of tiles), CPUs per task, more sbatch flags (partition, account, time), the features
# stage's flags, and where job scripts and logs go.
CHUNKS ?= 1
MOSAIC_CHUNKS ?= $(CHUNKS)
SLURM_CPUS ?= 1
SLURM_FLAGS ?=
FEATURES_FLAGS ?=
SLURM_LOGS ?= $(WORK)/slurm

MAP_IO = --capture $(CAPTURE) --work $(WORK) --threads $(MAP_THREADS)
REGION_IDS := $(shell seq 0 $$(( $(REGIONS) - 1 )))
REGION_POSES := $(foreach r,$(REGION_IDS),$(WORK)/regions/$(r).poses)

.PHONY: map mosaic match loops optimize link
map: $(WORK)/poses.csv
mosaic: $(WORK)/mosaic/mosaic.tif
link: $(WORK)/poses.csv

ifeq ($(SCHEDULER),slurm)
SLURM_MAP = bash $(MAPPING_MK_DIR)slurm/map.sh --mgps $(MGPS) --capture $(CAPTURE) \
  --work $(WORK) --chunks $(CHUNKS) --mosaic-chunks $(MOSAIC_CHUNKS) --regions $(REGIONS) --cpus $(SLURM_CPUS) --logs $(SLURM_LOGS) \
  --sbatch "$(SLURM_FLAGS)" --features-flags "$(FEATURES_FLAGS)" --match-flags "$(MATCH_FLAGS)" \
  --loops-flags "$(LOOPS_FLAGS)" --optimize-flags "$(OPTIMIZE_FLAGS)" --link-flags "$(LINK_FLAGS)" \
  --mosaic-flags "$(MOSAIC_FLAGS)" --wait

$(WORK)/poses.csv: $(CAPTURE)/frames.csv
	$(SLURM_MAP) --until link

$(WORK)/mosaic/mosaic.tif: $(WORK)/poses.csv
	$(SLURM_MAP) --from mosaic

match loops optimize:
	@echo "mapping.mk: with SCHEDULER=slurm, make map (through link) or mosaic" >&2; exit 2
else
match: $(WORK)/graph/sequential.pairs
loops: $(WORK)/graph/loops.pairs
optimize: $(REGION_POSES)

$(WORK)/graph/sequential.pairs: $(WORK)/features/settings.txt
	$(MGPS) match $(MAP_IO) $(MATCH_FLAGS)

$(WORK)/graph/loops.pairs: $(WORK)/graph/sequential.pairs
	$(MGPS) loops $(MAP_IO) $(LOOPS_FLAGS)

# One job per region.
$(WORK)/regions/%.poses: $(WORK)/graph/loops.pairs
	$(MGPS) optimize $(MAP_IO) --regions $(REGIONS) --region $* $(OPTIMIZE_FLAGS)

$(WORK)/poses.csv: $(REGION_POSES)
	$(MGPS) link $(MAP_IO) --regions $(REGIONS) $(LINK_FLAGS)

$(WORK)/mosaic/mosaic.tif: $(WORK)/poses.csv
	$(MGPS) mosaic $(MAP_IO) $(MOSAIC_FLAGS)
endif
