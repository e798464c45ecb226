#!/usr/bin/env bash
# Maps a small synthetic capture twice, here with scripts/mapping.mk and through Slurm (a
# one-node cluster, scripts/slurm/one-node-cluster.sh; scripts/mapping.mk SCHEDULER=slurm, whose
# scripts/slurm/map.sh waits with sbatch --wait), and checks that both give the same files byte
# for byte: poses.csv, the pairs (loops.pairs merged from the loops array's chunks), every
# frame's features, and the mosaic (made by the mosaic array and its merge): preview.png, and
# mosaic.tif and mosaic.txt but for the generation id each mosaic run draws anew (and the TIFF's
# DateTime). Then a failed task: map.sh names it and
# the command that resubmits it, the jobs after it are cancelled, and the task resubmitted alone
# (then the stages after it) gives the same poses.csv.
# If the daemons cannot start, the test says why and fails.
#   usage: slurm_map_test.sh MGPS SOURCE_DIR
set -euo pipefail
MGPS=$1
SRC=$2
T=$(mktemp -d "${TMPDIR:-/tmp}/mgps_slurm_map.XXXXXX")
CLUSTER=$T/cluster
cleanup() {
  bash "$SRC/scripts/slurm/one-node-cluster.sh" stop "$CLUSTER" >/dev/null 2>&1 || true
  rm -rf "$T"
}
trap cleanup EXIT
trap 'exit 1' INT TERM
fail() {
  echo "FAIL: $*" >&2
  exit 1
}

# About 40 frames in 3 sweeps.
"$MGPS" synth --quiet --texture asphalt --width 320 --height 256 --area 0.16x0.12 --seed 11 \
  --session database --out "$T/capture"
frames=$(($(wc -l <"$T/capture/frames.csv") - 1))
echo "capture: $frames frames"

# Here, as today: features, then make -f scripts/mapping.mk.
start=$(date +%s)
"$MGPS" features --quiet --capture "$T/capture" --work "$T/local" --threads 2
make -s -f "$SRC/scripts/mapping.mk" MGPS="$MGPS" CAPTURE="$T/capture" WORK="$T/local" REGIONS=2 \
  MAP_THREADS=2 map
make -s -f "$SRC/scripts/mapping.mk" MGPS="$MGPS" CAPTURE="$T/capture" WORK="$T/local" REGIONS=2 \
  MAP_THREADS=2 mosaic
echo "local run: $(($(date +%s) - start)) s"
[ -s "$T/local/poses.csv" ] || fail "the local run wrote no poses.csv"

# Through Slurm.
bash "$SRC/scripts/slurm/one-node-cluster.sh" start "$CLUSTER" ||
  fail "the one-node Slurm cluster did not start (reason above); this test needs munged, slurmctld and slurmd"
export SLURM_CONF=$CLUSTER/slurm.conf
start=$(date +%s)
make -s -f "$SRC/scripts/mapping.mk" SCHEDULER=slurm MGPS="$MGPS" CAPTURE="$T/capture" WORK="$T/slurm" \
  CHUNKS=3 REGIONS=2 map || fail "mapping through Slurm failed (logs in $T/slurm/slurm)"
# The mosaic in 4 parts (more than its reduced levels have rows of tiles: some parts hold none
# of those).
make -s -f "$SRC/scripts/mapping.mk" SCHEDULER=slurm MGPS="$MGPS" CAPTURE="$T/capture" WORK="$T/slurm" \
  CHUNKS=3 MOSAIC_CHUNKS=4 REGIONS=2 mosaic || fail "the mosaic through Slurm failed (logs in $T/slurm/slurm)"
echo "slurm run: $(($(date +%s) - start)) s"

# The jobs and tasks: 10 jobs (features..link, then the mosaic's two), 3 + 1 + 3 + 1 + 3 + 1 +
# 2 + 1 + 4 + 1 tasks, each with its log.
jobs=$T/slurm/slurm/jobs.txt
[ "$(awk '{print $1}' "$jobs" | tr '\n' ' ')" = \
  "features features-all match match-merge loops loops-merge optimize link mosaic mosaic-merge " ] ||
  fail "unexpected jobs: $(cat "$jobs")"
[ "$(awk '{s += $3} END {print s}' "$jobs")" = 20 ] || fail "expected 20 tasks: $(cat "$jobs")"
for log in features-0 features-1 features-2 features-all match-0 match-1 match-2 match-merge loops-0 loops-1 \
  loops-2 loops-merge optimize-0 optimize-1 link mosaic-0 mosaic-1 mosaic-2 mosaic-3 mosaic-merge; do
  grep -q "mgps-slurm: .* end " "$T/slurm/slurm/$log.log" || fail "task log $log.log did not end: $(cat "$T/slurm/slurm/$log.log")"
done
grep -q "chunk 2-of-3" "$T/slurm/slurm/match-2.log" || fail "match task 2 did not match chunk 2 of 3"
grep -q "loops: chunk 2-of-3" "$T/slurm/slurm/loops-2.log" || fail "loops task 2 did not match chunk 2 of 3"
grep -q "mosaic: part 3-of-4" "$T/slurm/slurm/mosaic-3.log" || fail "mosaic task 3 did not render part 3 of 4"
# The merge took the chunks' matches (all of the first round's candidates) rather than matching them.
reused=$(sed -n 's/.*loops: \([0-9]*\) of [0-9]* candidates. matches taken from the 3 chunk files.*/\1/p' \
  "$T/slurm/slurm/loops-merge.log")
chunk_pairs=$(cat "$T"/slurm/graph/chunks/loops-*-of-3.pairs.txt | grep -vc '^#')
echo "loops: the chunks matched $chunk_pairs of the first round's candidates; the merge reused $reused candidates' results"
[ -n "$reused" ] && [ "$reused" -gt 0 ] || fail "the loops merge reused no chunk match: $(cat "$T/slurm/slurm/loops-merge.log")"
grep -q "tiles from 4 parts" "$T/slurm/slurm/mosaic-merge.log" || fail "the mosaic merge did not read the 4 parts"

# Byte for byte the local run's outputs.
for f in poses.csv database.txt graph/sequential.pairs graph/initial_poses.csv graph/loops.pairs \
  regions/0.poses regions/1.poses features/settings.txt; do
  cmp "$T/local/$f" "$T/slurm/$f" || fail "$f differs between the local and the Slurm run"
done
for feat in "$T"/local/features/*.feat; do
  cmp "$feat" "$T/slurm/features/$(basename "$feat")" || fail "features $(basename "$feat") differ"
done
echo "poses.csv, pairs, regions and $(ls "$T"/local/features/*.feat | wc -l) feature files identical"
# The mosaic: preview.png is the same file; mosaic.tif and mosaic.txt are the same bytes once the
# generation id (new to each run, in the TIFF's ImageDescription and the txt) and the TIFF's
# DateTime tag (the second OpenImageIO wrote it) are blanked.
cmp "$T/local/mosaic/preview.png" "$T/slurm/mosaic/preview.png" || fail "preview.png differs"
gen_local=$(awk '$1 == "generation" {print $2}' "$T/local/mosaic/mosaic.txt")
gen_slurm=$(awk '$1 == "generation" {print $2}' "$T/slurm/mosaic/mosaic.txt")
[ -n "$gen_local" ] && [ -n "$gen_slurm" ] && [ "$gen_local" != "$gen_slurm" ] ||
  fail "generations '$gen_local' and '$gen_slurm': expected two different ids"
for f in mosaic.tif mosaic.txt; do
  blank='s/\d{4}:\d\d:\d\d \d\d:\d\d:\d\d/0000:00:00 00:00:00/g'
  cmp <(perl -0777 -pe "s/$gen_local/GENERATION-ID-XX/g; $blank" "$T/local/mosaic/$f") \
    <(perl -0777 -pe "s/$gen_slurm/GENERATION-ID-XX/g; $blank" "$T/slurm/mosaic/$f") ||
    fail "mosaic/$f differs between the local and the Slurm run (beyond the generation id)"
done
grep -q "$gen_slurm" "$T/slurm/mosaic/mosaic.tif" || fail "the merged mosaic.tif does not carry its generation"
echo "mosaic: preview.png identical, mosaic.tif ($(wc -c <"$T/slurm/mosaic/mosaic.tif") bytes) and mosaic.txt identical but for the generation id and DateTime"
# The capture's sequence breaks, so the merge's second pass (pairs across steps no chunk's
# accepted pair spans) adds pairs to those of the chunks: that part of the merge is exercised.
chunk_pairs=$(cat "$T"/slurm/graph/chunks/sequential-*-of-3.pairs.txt | grep -vc '^#')
all_pairs=$(grep -vc '^#' "$T/slurm/graph/sequential.pairs.txt")
echo "pairs: $chunk_pairs from the chunks, $all_pairs after the merge"
[ "$all_pairs" -gt "$chunk_pairs" ] || fail "the merge's second pass found nothing: the capture no longer tests it"

# A failed task, resubmitted alone: the last frame of match chunk 2 of 4 is damaged, so that task
# fails and the jobs after it are cancelled; repaired, the task is resubmitted with sbatch
# --array=2 and the stages after it with --from match-merge --after, and the map is the same.
n=$frames
victim=$(awk -F, -v row=$((3 * n / 4)) 'NR == row + 1 {print $2}' "$T/capture/frames.csv")
feat=$T/slurm/features/$(basename "${victim%.*}").feat
[ -f "$feat" ] || fail "no features file $feat"
head -c 40 "$T/local/features/$(basename "$feat")" >"$feat"
rm "$T/slurm/poses.csv" "$T/slurm/graph/sequential.pairs"
set +e
out=$(bash "$SRC/scripts/slurm/map.sh" --mgps "$MGPS" --capture "$T/capture" --work "$T/slurm" --chunks 4 \
  --regions 2 --from match --until link --logs "$T/failed" --wait 2>&1)
rc=$?
set -e
echo "$out"
[ "$rc" -ne 0 ] || fail "map.sh exited 0 though a match task failed"
grep -q "match task 2 (job [0-9]*): FAILED" <<<"$out" || fail "map.sh did not name the failed task"
grep -q "resubmit it: sbatch --array=2 $T/failed/jobs/match.sbatch" <<<"$out" ||
  fail "map.sh did not say how to resubmit the failed task"
for k in 0 1 3; do
  grep -q "mgps-slurm: match task $k end" "$T/failed/match-$k.log" || fail "match task $k did not complete"
done
grep -q "match-merge task 0 (job [0-9]*): CANCELLED" <<<"$out" || fail "the job after the failed one was not cancelled"
grep -q "$(basename "$feat")" "$T/failed/match-2.log" || fail "the failed task's log does not name the damaged file"
[ ! -e "$T/slurm/poses.csv" ] || fail "a failed run wrote poses.csv"

cp "$T/local/features/$(basename "$feat")" "$feat"
job=$(sbatch --parsable --array=2 "$T/failed/jobs/match.sbatch")
bash "$SRC/scripts/slurm/map.sh" --mgps "$MGPS" --capture "$T/capture" --work "$T/slurm" --chunks 4 --regions 2 \
  --from match-merge --until link --after "${job%%;*}" --logs "$T/failed" --wait ||
  fail "the stages after the resubmitted task failed"
grep -q "mgps-slurm: match task 2 end" "$T/failed/match-2.log" || fail "the resubmitted task did not complete"
cmp "$T/local/poses.csv" "$T/slurm/poses.csv" || fail "poses.csv after the resubmission differs from the local run's"
cmp "$T/local/graph/sequential.pairs" "$T/slurm/graph/sequential.pairs" || fail "sequential.pairs differs"
echo "PASS"
