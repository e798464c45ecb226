# Make rules of the mapping and stitching stages (docs/mapping.md), on one capture and one work
# folder. Include from scripts/pipeline.mk, or run directly:
#   make -f scripts/mapping.mk MGPS=build/mgps CAPTURE=data/asphalt/database WORK=data/asphalt/work REGIONS=4 -j
# Needs $(WORK)/features/settings.txt (mgps features); every target is a stage's output, so
# `make -j` optimizes the regions as separate jobs and reruns only what changed.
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

MAP_IO = --capture $(CAPTURE) --work $(WORK) --threads $(MAP_THREADS)
REGION_IDS := $(shell seq 0 $$(( $(REGIONS) - 1 )))
REGION_POSES := $(foreach r,$(REGION_IDS),$(WORK)/regions/$(r).poses)

.PHONY: map mosaic match loops optimize link
map: $(WORK)/poses.csv
mosaic: $(WORK)/mosaic/mosaic.tif
match: $(WORK)/graph/sequential.pairs
loops: $(WORK)/graph/loops.pairs
optimize: $(REGION_POSES)
link: $(WORK)/poses.csv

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
