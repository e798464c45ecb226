# The paper's experiments as Make targets (docs/evaluation.md records what was run and the
# numbers). Each run is scripts/pipeline.mk on its own folder, so `make -j` runs textures in
# parallel and a rerun only redoes what changed.
#   make -f scripts/experiments.mk MGPS=build/mgps paper-table1      (or: make paper-table1)
#   make -f scripts/experiments.mk MGPS=build/mgps AREA=0.5x0.5 TEST_FRAMES=50 paper-table1
MGPS ?= build/mgps
EXP ?= experiments
TEXTURES ?= asphalt coarse-asphalt concrete granite carpet tiles wood
AREA ?= 1.0x1.0
TEST_FRAMES ?= 100
WIDTH ?= 1280
HEIGHT ?= 1024
# Map poses of the databases: mapped (the full pipeline) or truth.
POSES ?= mapped
THREADS ?= 0
# The robustness sweeps: texture, occluded fractions, motion blur lengths (px).
ROBUST_TEXTURE ?= asphalt
OCCLUSIONS ?= 0 0.1 0.2 0.3 0.4 0.5
BLURS ?= 0 2 4 8 12 16
ROBUST_TEST_FRAMES ?= 40

PIPE = $(MAKE) --no-print-directory -f scripts/pipeline.mk MGPS=$(MGPS) AREA=$(AREA) \
       TEST_FRAMES=$(TEST_FRAMES) WIDTH=$(WIDTH) HEIGHT=$(HEIGHT) POSES=$(POSES) THREADS=$(THREADS)
empty :=
space := $(empty) $(empty)
comma := ,
commas = $(subst $(space),$(comma),$(strip $(1)))

T1 := $(EXP)/table1
T2 := $(EXP)/table2
RB := $(EXP)/robustness

.PHONY: paper-table1 paper-table2 robustness robustness-hard simulate-path simulate-path-hard
paper-table1: $(T1)/summary.md
paper-table2: $(T2)/summary.md
robustness: $(RB)/occlusion/summary.md $(RB)/blur/summary.md
robustness-hard: $(EXP)/robustness-hard/summary.md
simulate-path: $(EXP)/simulate-path/summary.json
simulate-path-hard: $(EXP)/simulate-path-hard/summary.json

# Table 1: every texture, a database and a test session on another day, 8 and 16 dims.
$(T1)/%/run-8/eval/eval.json:
	$(PIPE) TEXTURE=$* OUT=$(T1)/$* DIMS=8 report
$(T1)/%/run-16/eval/eval.json: $(T1)/%/run-8/eval/eval.json
	$(PIPE) TEXTURE=$* OUT=$(T1)/$* DIMS=16 report
T1_EVALS := $(foreach t,$(TEXTURES),$(T1)/$(t)/run-8/eval/eval.json $(T1)/$(t)/run-16/eval/eval.json)
$(T1)/summary.md: $(T1_EVALS)
	$(MGPS) report --summary $(call commas,$^) --out $(T1) \
	  --title "mgps on synthetic ground: success per texture (layout of the paper's Table 1)"

# Table 2: a PCA basis trained on each texture and on the union, crossed with every texture's
# test session (16 dims; the maps and test sessions of Table 1 are reused).
$(T2)/basis-%.pca: $(T1)/%/run-16/eval/eval.json
	$(MGPS) pca --captures $(T1)/$*/database --out $@ --threads $(THREADS)
$(T2)/basis-union.pca: $(foreach t,$(TEXTURES),$(T1)/$(t)/run-16/eval/eval.json)
	$(MGPS) pca --captures $(call commas,$(foreach t,$(TEXTURES),$(T1)/$(t)/database)) --out $@ --threads $(THREADS)
BASES := $(TEXTURES) union
# The cells of one texture share its map and test session (made by Table 1): SHARED_MAP=1.
define table2_cell
$(T2)/cells/$(1)--$(2).stamp: $(T2)/basis-$(2).pca $(T1)/$(1)/run-16/eval/eval.json
	$$(PIPE) TEXTURE=$(1) OUT=$(T1)/$(1) DIMS=16 BASIS=$(T2)/basis-$(2).pca VARIANT="basis $(2)" SHARED_MAP=1 eval
	mkdir -p $(T2)/cells && touch $$@
endef
$(foreach t,$(TEXTURES),$(foreach b,$(BASES),$(eval $(call table2_cell,$(t),$(b)))))
T2_CELLS := $(foreach t,$(TEXTURES),$(foreach b,$(BASES),$(T2)/cells/$(t)--$(b).stamp))
$(T2)/summary.md: $(T2_CELLS)
	$(MGPS) report --summary $(call commas,$(foreach t,$(TEXTURES),$(foreach b,$(BASES),$(T1)/$(t)/run-16-basis_$(b)/eval/eval.json))) \
	  --matrix --out $(T2) --title "mgps: success (16 dims) per texture and PCA basis (layout of the paper's Table 2)"

# Robustness: success against the occluded fraction and the motion blur length, on one map. The
# map (capture, features, mapping) is made once, first; the cells, each with its own test session
# and database, then run on it in parallel under make -j (SHARED_MAP=1: none remakes the map).
$(RB)/map/map.stamp:
	$(PIPE) TEXTURE=$(ROBUST_TEXTURE) OUT=$(RB)/map DIMS=16 map-inputs
	touch $@
define robust_cell
$(RB)/cells/$(1)-$(2).stamp: $(RB)/map/map.stamp
	$$(PIPE) TEXTURE=$(ROBUST_TEXTURE) OUT=$(RB)/map DIMS=16 TEST_NAME=test-$(1)-$(2) \
	  TEST_FRAMES=$(ROBUST_TEST_FRAMES) SHARED_MAP=1 \
	  TEST_FLAGS="$(3)" VARIANT="$(1) $(2)" eval
	mkdir -p $(RB)/cells && touch $$@
endef
$(foreach o,$(OCCLUSIONS),$(eval $(call robust_cell,occluded,$(o),--occluded-fraction $(o))))
$(foreach b,$(BLURS),$(eval $(call robust_cell,blur,$(b),--motion-blur-px $(b))))
$(RB)/occlusion/summary.md: $(foreach o,$(OCCLUSIONS),$(RB)/cells/occluded-$(o).stamp)
	$(MGPS) report --summary $(call commas,$(foreach o,$(OCCLUSIONS),$(RB)/map/run-16-occluded_$(o)/eval/eval.json)) \
	  --matrix --out $(RB)/occlusion --title "mgps: success against the occluded fraction of a frame"
$(RB)/blur/summary.md: $(foreach b,$(BLURS),$(RB)/cells/blur-$(b).stamp)
	$(MGPS) report --summary $(call commas,$(foreach b,$(BLURS),$(RB)/map/run-16-blur_$(b)/eval/eval.json)) \
	  --matrix --out $(RB)/blur --title "mgps: success against motion blur length (px)"

# Robustness on a hard day (docs/evaluation.md): every texture family and two photographs of real
# ground (mgps synth --photo), each mapped with the truth poses, then a test session with every
# hard-day condition (mgps synth --hard-day: height per run, perspective tilt, cart light, sun,
# shadows, gain, gamma, noise, motion blur, defocus, JPEG, occluders), located and evaluated at 8
# and 16 dims. The summary has the Table 1 layout plus the success per condition.
#   make -f scripts/experiments.mk MGPS=build/mgps robustness-hard
#   make -f scripts/experiments.mk MGPS=build/mgps TEXTURES=asphalt TEST_FRAMES=10 AREA=0.2x0.2 \
#     HARD_WIDTH=320 HARD_HEIGHT=240 HARD_PHOTOS= robustness-hard      (a quick try)
# Its size: AREA= and TEST_FRAMES= when given, else 0.33 m x 0.33 m (a photo's extent: 2048 px at
# 0.16 mm) and 200 test frames; 640x480 frames at 0.16 mm per pixel, so a map is 6 x 7 = 42
# frames (sized for roughly 20-30 minutes on 2 cores: two runs took 41 s at 60 test frames).
# The seed fixes the session's mounting tilt: 11 gives about 0.7 deg, so frames fall on both sides
# of the 1 deg tilt column and some are clean (seed 7, about 1.3 deg, tilts nearly every frame).
PHOTO_DIR ?= ../shared/data
HARD_PHOTOS ?= $(PHOTO_DIR)/asphalt_cc0_2k.jpg $(PHOTO_DIR)/pavers_cc0_2k.jpg
PHOTO_MM_PER_PX ?= 0.16
given = $(filter command% environment%,$(origin $(1)))
HARD_AREA ?= $(if $(call given,AREA),$(AREA),0.33x0.33)
HARD_TEST_FRAMES ?= $(if $(call given,TEST_FRAMES),$(TEST_FRAMES),200)
HARD_WIDTH ?= 640
HARD_HEIGHT ?= 480
HARD_MM_PER_PX ?= 0.16
HARD_SEED ?= 11
# Extra flags of the hard-day test sessions (e.g. --no-jpeg, --tilt-mount-deg 3).
HARD_FLAGS ?=
HD := $(EXP)/robustness-hard
# Runs: the texture families by name, the photos as photo-<file stem>.
hard_photo_set = photo-$(basename $(notdir $(1)))
HARD_SETS := $(TEXTURES) $(foreach p,$(HARD_PHOTOS),$(call hard_photo_set,$(p)))
HARD_SYNTH = $(MGPS) synth --area $(HARD_AREA) --seed $(HARD_SEED) --width $(HARD_WIDTH) \
             --height $(HARD_HEIGHT) --mm-per-px $(HARD_MM_PER_PX) --threads $(THREADS)
# The captures are made here (pipeline.mk's synth cannot take a photo); pipeline.mk does the rest.
HARD_PIPE = $(MAKE) --no-print-directory -f scripts/pipeline.mk MGPS=$(MGPS) POSES=truth THREADS=$(THREADS)
define hard_run
$(HD)/$(1)/database/frames.csv:
	$$(HARD_SYNTH) $(2) --session database --out $(HD)/$(1)/database
$(HD)/$(1)/test/frames.csv:
	$$(HARD_SYNTH) $(2) --session test --test-frames $$(HARD_TEST_FRAMES) --hard-day $$(HARD_FLAGS) \
	  --out $(HD)/$(1)/test
$(HD)/$(1)/run-8/eval/eval.json: $(HD)/$(1)/database/frames.csv $(HD)/$(1)/test/frames.csv
	$$(HARD_PIPE) TEXTURE=$(1) OUT=$(HD)/$(1) DIMS=8 eval
$(HD)/$(1)/run-16/eval/eval.json: $(HD)/$(1)/run-8/eval/eval.json
	$$(HARD_PIPE) TEXTURE=$(1) OUT=$(HD)/$(1) DIMS=16 eval
endef
$(foreach t,$(TEXTURES),$(eval $(call hard_run,$(t),--texture $(t))))
$(foreach p,$(HARD_PHOTOS),$(eval $(call hard_run,$(call hard_photo_set,$(p)),--photo $(p) --photo-mm-per-px $(PHOTO_MM_PER_PX))))
HARD_EVALS := $(foreach s,$(HARD_SETS),$(HD)/$(s)/run-8/eval/eval.json $(HD)/$(s)/run-16/eval/eval.json)
$(HD)/summary.md: $(HARD_EVALS)
	$(MGPS) report --summary $(call commas,$^) --out $(HD) \
	  --title "mgps on a hard day: success per texture, and per condition"

# The robot that follows a path on mgps fixes (docs/tracking.md, "Following a path"): mgps
# simulate-path's defaults, a 20 m figure-eight (radius 300 mm) over 1.37 x 0.77 m of asphalt mapped
# from the truth, 640x480 frames at 0.16 mm per pixel at 10 Hz, 500 mm/s, wheel odometry 2 % and
# 1.5 % off per wheel with a 0.002 rad/m heading bias; the same robot on odometry alone beside it.
# simulate-path-hard: the robot's frames on a hard day, on the same map (--map).
#   make -f scripts/experiments.mk MGPS=build/mgps simulate-path      (or: make simulate-path)
SIM_FLAGS ?=
$(EXP)/simulate-path/summary.json:
	$(MGPS) simulate-path --out $(EXP)/simulate-path --threads $(THREADS) $(SIM_FLAGS)
	$(MGPS) report --simulation $(EXP)/simulate-path --out $(EXP)/simulate-path/report
$(EXP)/simulate-path-hard/summary.json: $(EXP)/simulate-path/summary.json
	$(MGPS) simulate-path --out $(EXP)/simulate-path-hard --map $(EXP)/simulate-path/map --hard-day \
	  --threads $(THREADS) $(SIM_FLAGS)
	$(MGPS) report --simulation $(EXP)/simulate-path-hard --out $(EXP)/simulate-path-hard/report

# Maps in shards, searched near a prior (docs/scale.md): sparse synthetic sites of 1, 4, 16 and
# 64 square tiles of SCALE_SHARD_M metres, one mapped patch each (scripts/scale_shards.sh), each
# built in tiles from the truth poses and located with a coarse prior (a fix PRIOR_ERROR_M off,
# radius 5 m) and without one; scale.md is the table. About 4 minutes on 2 cores.
#   make -f scripts/experiments.mk MGPS=build/mgps scale
SCALE_TILES ?= 1 4 16 64
SCALE_SHARD_M ?= 10
SCALE_QUERIES ?= 128
PRIOR_ERROR_M ?= 2
SC := $(EXP)/scale
.PHONY: scale
scale: $(SC)/scale.md
$(SC)/scale.md:
	rm -f $(SC)/scale.csv
	for n in $(SCALE_TILES); do \
	  MGPS=$(MGPS) OUT=$(SC) THREADS=$(THREADS) SHARD_M=$(SCALE_SHARD_M) QUERIES=$(SCALE_QUERIES) \
	    PRIOR_ERROR_M=$(PRIOR_ERROR_M) PRIOR_RADIUS_M=5 scripts/scale_shards.sh $$n > /dev/null || exit 1; \
	done
	awk -F, 'NR == 1 { next } { \
	    if (NR == 2) { base_p = $$24; base_a = $$25; \
	      print "| tiles | map frames | map features | tiles KiB | prior: tiles / query | m^2 searched | CPU ms / query | wall ms / query | peak RSS MiB | correct | wrong | no prior: tiles | m^2 searched | CPU ms / query | wall ms / query | peak RSS MiB | correct | wrong |"; \
	      print "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" } \
	    printf "| %s | %s | %s | %s | %s | %s | %s (%.2fx) | %s | %s | %d / %d | %d | %s | %s | %s (%.2fx) | %s | %s | %d / %d | %d |\n", \
	      $$2, $$3, $$4, $$5, $$13, $$14, $$24, $$24 / base_p, $$10, $$12, $$8, $$6, $$9, \
	      $$22, $$23, $$25, $$25 / base_a, $$19, $$21, $$17, $$15, $$18 }' \
	  $(SC)/scale.csv > $@
	cat $@
