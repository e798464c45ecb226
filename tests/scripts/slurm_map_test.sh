#!/usr/bin/env bash
# Maps a small synthetic capture twice, here with scripts/mapping.mk and through Slurm (a
# one-node cluster, scripts/slurm/one-node-cluster.sh; scripts/mapping.mk SCHEDULER=slurm, whose
# scripts/slurm/map.sh waits with sbatch --wait), and checks that both give the same files byte
# for byte: poses.csv, the pairs, every frame's features. Then a failed task: map.sh names it and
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
echo "local run: $(($(date +%s) - start)) s"
[ -s "$T/local/poses.csv" ] || fail "the local run wrote no poses.csv"

# Through Slurm.
bash "$SRC/scripts/slurm/one-node-cluster.sh" start "$CLUSTER" ||
  fail "the one-node Slurm cluster did not start (reason above); this test needs munged, slurmctld and slurmd"
export SLURM_CONF=$CLUSTER/slurm.conf
start=$(date +%s)
make -s -f "$SRC/scripts/mapping.mk" SCHEDULER=slurm MGPS="$MGPS" CAPTURE="$T/capture" WORK="$T/slurm" \
  CHUNKS=3 REGIONS=2 map || fail "mapping through Slurm failed (logs in $T/slurm/slurm)"
echo "slurm run: $(($(date +%s) - start)) s"

# The jobs and tasks: 7 jobs (features..link), 3 + 1 + 3 + 1 + 1 + 2 + 1 tasks, each with its log.
jobs=$T/slurm/slurm/jobs.txt
[ "$(awk '{print $1}' "$jobs" | tr '\n' ' ')" = "features features-all match match-merge loops optimize link " ] ||
  fail "unexpected jobs: $(cat "$jobs")"
[ "$(awk '{s += $3} END {print s}' "$jobs")" = 12 ] || fail "expected 12 tasks: $(cat "$jobs")"
for log in features-0 features-1 features-2 features-all match-0 match-1 match-2 match-merge loops optimize-0 \
  optimize-1 link; do
  grep -q "mgps-slurm: .* end " "$T/slurm/slurm/$log.log" || fail "task log $log.log did not end: $(cat "$T/slurm/slurm/$log.log")"
done
grep -q "chunk 2-of-3" "$T/slurm/slurm/match-2.log" || fail "match task 2 did not match chunk 2 of 3"

# Byte for byte the local run's outputs.
for f in poses.csv database.txt graph/sequential.pairs graph/initial_poses.csv graph/loops.pairs \
  regions/0.poses regions/1.poses features/settings.txt; do
  cmp "$T/local/$f" "$T/slurm/$f" || fail "$f differs between the local and the Slurm run"
done
for feat in "$T"/local/features/*.feat; do
  cmp "$feat" "$T/slurm/features/$(basename "$feat")" || fail "features $(basename "$feat") differ"
done
echo "poses.csv, pairs, regions and $(ls "$T"/local/features/*.feat | wc -l) feature files identical"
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
