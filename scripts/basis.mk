# Regenerates the universal PCA basis that ships with mgps (database/data/universal.pca):
# one small synthetic capture per texture family, then `mgps pca` over their union (paper
# Table 2: a basis trained on the union of textures is as good as a per-texture one).
#   make -f scripts/basis.mk MGPS=build/mgps            # writes database/data/universal.pca
#   make -f scripts/basis.mk MGPS=build/mgps OUT=/tmp/b BASIS=/tmp/b/test.pca
# The frames are rendered at the paper's 0.16 mm per pixel (descriptor statistics depend on the
# ground scale, not on the frame size), on seeds not used by the tests or the demo.
MGPS ?= build/mgps
OUT ?= $(dir $(MGPS))basis-captures
BASIS ?= database/data/universal.pca
TEXTURES ?= asphalt coarse-asphalt concrete granite carpet tiles wood
SEED ?= 1001
AREA ?= 0.3x0.3
WIDTH ?= 640
HEIGHT ?= 512
THREADS ?= 0
FRAMES_PER_CAPTURE ?= 16
FEATURES_PER_FRAME ?= 400

CAPTURES := $(foreach t,$(TEXTURES),$(OUT)/$(t)/frames.csv)
comma := ,
empty :=
space := $(empty) $(empty)

.PHONY: basis
basis: $(BASIS)

# A new mgps regenerates the captures in place (--force: synth refuses an existing capture).
$(OUT)/%/frames.csv: $(MGPS)
	$(MGPS) synth --quiet --force --texture $* --area $(AREA) --seed $(SEED) --width $(WIDTH) \
	  --height $(HEIGHT) --threads $(THREADS) --out $(OUT)/$*

$(BASIS): $(CAPTURES)
	$(MGPS) pca --captures $(subst $(space),$(comma),$(foreach t,$(TEXTURES),$(OUT)/$(t))) \
	  --frames-per-capture $(FRAMES_PER_CAPTURE) --features-per-frame $(FEATURES_PER_FRAME) \
	  --threads $(THREADS) --out $(BASIS)
