#!/usr/bin/env bash
# One row of the shard scaling experiment (`make -f scripts/experiments.mk scale`,
# docs/scale.md): a sparse synthetic site of N = n x n square tiles of SHARD_M metres, each with
# one mapped patch of PATCH metres (its own ground seed) at the tile's centre; a test session of
# QUERIES frames spread over the patches; the map built from the truth poses in tiles
# (build-db --shard-m); the queries located with a prior (the truth centre moved PRIOR_ERROR_M in
# a direction of its own, like a coarse GPS fix) of radius PRIOR_RADIUS_M, and without one.
# Appends a CSV row to OUT/scale.csv.
#   scripts/scale_shards.sh N            (environment: MGPS, OUT, THREADS and the sizes below)
set -euo pipefail
N=${1:?usage: scale_shards.sh TILES (a square: 1, 4, 16, 64)}
MGPS=${MGPS:-build/mgps}
OUT=${OUT:-experiments/scale}
THREADS=${THREADS:-0}
SHARD_M=${SHARD_M:-10}
PATCH_W_M=${PATCH_W_M:-0.4}
PATCH_H_M=${PATCH_H_M:-0.2}
WIDTH=${WIDTH:-160}
HEIGHT=${HEIGHT:-128}
MM_PER_PX=${MM_PER_PX:-0.5}
QUERIES=${QUERIES:-128}
PRIOR_ERROR_M=${PRIOR_ERROR_M:-2}
PRIOR_RADIUS_M=${PRIOR_RADIUS_M:-5}
TEXTURE=${TEXTURE:-asphalt}
# Each locate runs this many times; the fastest run's times are reported (the machine is shared).
REPEATS=${REPEATS:-3}

n=$(awk -v N="$N" 'BEGIN { n = int(sqrt(N) + 0.5); if (n * n != N) exit 1; print n }') ||
  { echo "scale_shards.sh: $N tiles is not a square" >&2; exit 2; }
MGPS=$(realpath "$MGPS")
mkdir -p "$OUT"
OUT=$(realpath "$OUT")
SIZE="--area ${PATCH_W_M}x${PATCH_H_M} --width $WIDTH --height $HEIGHT --mm-per-px $MM_PER_PX --texture $TEXTURE"
per_patch=$(( (QUERIES + N - 1) / N ))
MAP="$OUT/map-$N"
rm -rf "$MAP"
mkdir -p "$MAP/db" "$MAP/test" "$MAP/test-parts"

# Patch (i, j): its map px offset puts the patch's centre on the tile's centre.
offset() {  # i j -> "dx dy"
  awk -v i="$1" -v j="$2" -v s="$SHARD_M" -v w="$PATCH_W_M" -v h="$PATCH_H_M" -v mm="$MM_PER_PX" \
    'BEGIN { printf "%.6f %.6f\n", ((i + 0.5) * s - w / 2) * 1000 / mm, ((j + 0.5) * s - h / 2) * 1000 / mm }'
}

# Appends the frames of capture $1 (folder name $2 inside the composed capture) to $3, moved by
# ($4, $5) map px, indices and timestamps after the part's number $6.
append_frames() {
  awk -F, -v OFS=, -v pre="$2" -v dx="$4" -v dy="$5" -v k="$6" 'NR > 1 {
      $1 = $1 + k * 100000; $2 = pre "/" $2; $3 = $3 + k * 1000000000;
      $4 = sprintf("%.9f", $4 + dx); $5 = sprintf("%.9f", $5 + dy); print }' "$1/frames.csv" >> "$3"
}

header="index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded"
echo "$header" > "$MAP/db/frames.csv"
echo "$header" > "$MAP/test/frames.csv"
k=0
for ((j = 0; j < n; ++j)); do
  for ((i = 0; i < n; ++i)); do
    seed=$((100 + 8 * j + i))
    part="$OUT/patches/p${i}_${j}"
    if [ ! -f "$part/frames.csv" ]; then
      "$MGPS" synth $SIZE --seed $seed --session database --threads "$THREADS" --out "$part" --force > /dev/null
    fi
    "$MGPS" synth $SIZE --seed $seed --session test --test-frames $per_patch --threads "$THREADS" \
      --out "$MAP/test-parts/p${i}_${j}" > /dev/null
    ln -s "$part" "$MAP/db/p${i}_${j}"
    ln -s "$MAP/test-parts/p${i}_${j}" "$MAP/test/p${i}_${j}"
    read -r dx dy < <(offset $i $j)
    append_frames "$part" "p${i}_${j}" "$MAP/db/frames.csv" "$dx" "$dy" $k
    append_frames "$MAP/test-parts/p${i}_${j}" "p${i}_${j}" "$MAP/test/frames.csv" "$dx" "$dy" $k
    k=$((k + 1))
  done
done
sed 's/"name": "[^"]*"/"name": "shards-'"$N"'-database"/' "$OUT/patches/p0_0/capture.json" > "$MAP/db/capture.json"
sed 's/"name": "[^"]*"/"name": "shards-'"$N"'-test"/; s/"session": "database"/"session": "test"/' \
  "$MAP/test-parts/p0_0/capture.json" > "$MAP/test/capture.json"

# The priors: each test frame's true centre moved PRIOR_ERROR_M along its own direction.
awk -F, -v w="$WIDTH" -v h="$HEIGHT" -v e="$PRIOR_ERROR_M" -v mm="$MM_PER_PX" 'NR == 1 { print "image,x_px,y_px"; next }
  { cx = (w - 1) / 2; cy = (h - 1) / 2; c = cos($6); s = sin($6);
    x = $4 + $7 * (c * cx - s * cy); y = $5 + $7 * (s * cx + c * cy);
    a = (NR - 2) * 2.399963; r = e * 1000 / mm;
    printf "%s,%.3f,%.3f\n", $2, x + r * cos(a), y + r * sin(a) }' "$MAP/test/frames.csv" > "$MAP/priors.csv"

# Seconds and peak RSS (KiB) of a command, from /usr/bin/time -v.
timed() {  # log command...
  local log=$1; shift
  /usr/bin/time -v "$@" > "$log" 2>&1 || { tail -5 "$log" >&2; exit 1; }
}
field() { grep -F "$2" "$1" | head -1 | sed 's/.*: //'; }
seconds() {  # "h:mm:ss" or "m:ss.ss" -> seconds
  echo "$1" | awk -F: '{ s = 0; for (i = 1; i <= NF; ++i) s = s * 60 + $i; print s }'
}

timed "$MAP/build-db.log" "$MGPS" build-db --capture "$MAP/db" --work "$MAP/work" --poses truth --no-check-repeats \
  --shard-m "$SHARD_M" --threads "$THREADS"
for ((r = 1; r <= REPEATS; ++r)); do
  timed "$MAP/locate-prior.$r.log" "$MGPS" locate --db "$MAP/work/map.mgpsshards" --capture "$MAP/test" \
    --priors "$MAP/priors.csv" --prior-radius-m "$PRIOR_RADIUS_M" --threads "$THREADS" --out "$MAP/results-prior.csv"
  timed "$MAP/locate-all.$r.log" "$MGPS" locate --db "$MAP/work/map.mgpsshards" --capture "$MAP/test" \
    --threads "$THREADS" --out "$MAP/results-all.csv"
done

# The figures of a locate summary line.
summary() {  # log -> "queries localized correct wrong ms_per_query tiles area_m2"
  local line
  line=$(grep '^locate: ' "$1" | tail -1)
  echo "$line" | sed -E 's/^locate: ([0-9]+) of ([0-9]+) localized.*correct ([0-9]+) .*wrong localized ([0-9]+),.*wall ([0-9.]+) ms\/query.*, ([0-9.]+) tiles and ([0-9.]+) m\^2 searched.*/\2 \1 \3 \4 \5 \6 \7/'
}
cpu_s() { awk -v u="$(field "$1" "User time")" -v s="$(field "$1" "System time")" 'BEGIN { print u + s }'; }
frames=$(($(wc -l < "$MAP/db/frames.csv") - 1))
tiles=$(sed -nE 's/.*split into ([0-9]+) tiles.*/\1/p' "$MAP/build-db.log")
features=$(sed -nE 's/^build-db: [0-9]+ images, ([0-9]+) features.*/\1/p' "$MAP/build-db.log")
db_kib=$(du -sk "$MAP/work/map.tiles" | cut -f1)
row="$N,$tiles,$frames,$features,$db_kib"
cpu_ms=""
for run in prior all; do
  # The fastest of the repeats (the verdicts are the same in each: deterministic).
  # By CPU time (user + system over the queries): on a loaded machine wall time measures the load.
  best=""
  for ((r = 1; r <= REPEATS; ++r)); do
    log="$MAP/locate-$run.$r.log"
    cpu_r=$(cpu_s "$log")
    if [ -z "$best" ] || awk -v a="$cpu_r" -v b="$best_cpu" 'BEGIN { exit !(a < b) }'; then best=$log; best_cpu=$cpu_r; fi
  done
  cp "$best" "$MAP/locate-$run.log"
  read -r q loc cor wrong ms t area < <(summary "$MAP/locate-$run.log")
  wall=$(seconds "$(field "$MAP/locate-$run.log" "Elapsed (wall clock)")")
  rss=$(field "$MAP/locate-$run.log" "Maximum resident set size")
  row="$row,$q,$loc,$cor,$wrong,$ms,$wall,$(awk -v k="$rss" 'BEGIN { printf "%.1f", k / 1024 }'),$t,$area"
  cpu_ms="$cpu_ms,$(awk -v c="$best_cpu" -v q="$q" 'BEGIN { printf "%.1f", 1000 * c / q }')"
done
row="$row$cpu_ms"
if [ ! -f "$OUT/scale.csv" ]; then
  echo "tiles_asked,tiles,map_frames,map_features,tiles_kib,prior_queries,prior_localized,prior_correct,prior_wrong,prior_ms_per_query,prior_wall_s,prior_rss_mib,prior_tiles_per_query,prior_area_m2,all_queries,all_localized,all_correct,all_wrong,all_ms_per_query,all_wall_s,all_rss_mib,all_tiles_per_query,all_area_m2,prior_cpu_ms_per_query,all_cpu_ms_per_query" > "$OUT/scale.csv"
fi
echo "$row" >> "$OUT/scale.csv"
echo "$row"
