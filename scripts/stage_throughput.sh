#!/usr/bin/env bash
# Per-frame throughput of each mapping stage on this machine (docs/scale.md, the cost of a
# 10,000 m^2 site): a synthetic capture at the paper's scale (WIDTH x HEIGHT at 0.16 mm/px over
# AREA), then features, match, loops, optimize, link and build-db, each under /usr/bin/time -v.
# Writes OUT/throughput.csv: stage, frames, wall s, user + system CPU s, CPU s per frame, peak RSS MiB.
#   scripts/stage_throughput.sh          (environment: MGPS, OUT, THREADS, AREA, WIDTH, HEIGHT)
set -euo pipefail
MGPS=$(realpath "${MGPS:-build/mgps}")
OUT=${OUT:-experiments/throughput}
THREADS=${THREADS:-0}
AREA=${AREA:-0.8x0.6}
WIDTH=${WIDTH:-1280}
HEIGHT=${HEIGHT:-1024}
mkdir -p "$OUT"
OUT=$(realpath "$OUT")
rm -rf "$OUT/db" "$OUT/work" "$OUT"/*.log
"$MGPS" synth --area "$AREA" --width "$WIDTH" --height "$HEIGHT" --seed 3 --session database --threads "$THREADS" \
  --out "$OUT/db" > /dev/null 2>&1
frames=$(($(wc -l < "$OUT/db/frames.csv") - 1))
IO="--capture $OUT/db --work $OUT/work"
field() { grep -F "$2" "$1" | head -1 | sed 's/.*: //'; }
seconds() { echo "$1" | awk -F: '{ s = 0; for (i = 1; i <= NF; ++i) s = s * 60 + $i; print s }'; }
echo "stage,frames,wall_s,cpu_s,cpu_s_per_frame,peak_rss_mib" > "$OUT/throughput.csv"
run() {  # stage flags...
  local stage=$1; shift
  /usr/bin/time -v "$MGPS" "$stage" $IO "$@" --threads "$THREADS" > "$OUT/$stage.log" 2>&1 ||
    { tail -5 "$OUT/$stage.log" >&2; exit 1; }
  local wall cpu rss
  wall=$(seconds "$(field "$OUT/$stage.log" "Elapsed (wall clock)")")
  cpu=$(awk -v u="$(field "$OUT/$stage.log" "User time")" -v s="$(field "$OUT/$stage.log" "System time")" 'BEGIN { print u + s }')
  rss=$(field "$OUT/$stage.log" "Maximum resident set size")
  awk -v st="$stage" -v n="$frames" -v w="$wall" -v c="$cpu" -v r="$rss" \
    'BEGIN { printf "%s,%d,%.2f,%.2f,%.4f,%.1f\n", st, n, w, c, c / n, r / 1024 }' >> "$OUT/throughput.csv"
}
run features
run match
run loops
run optimize --regions 1 --region 0
run link --regions 1
run build-db
cat "$OUT/throughput.csv"
