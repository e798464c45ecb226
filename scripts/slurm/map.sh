#!/usr/bin/env bash
# Maps one capture on a Slurm cluster: each stage of docs/mapping.md is a job (an array where the
# stage splits), each task one mgps command with its own log, and each job starts after the one
# before it succeeded (--dependency=afterok). docs/scale.md#mapping-on-a-slurm-cluster.
#
#   features      array of CHUNKS  mgps features --chunks CHUNKS --chunk k   (frames of chunk k)
#   features-all  1 task           mgps features                             (checks all, settings.txt)
#   match         array of CHUNKS  mgps match --chunks CHUNKS --chunk k      (first pass of chunk k)
#   match-merge   1 task           mgps match --chunks CHUNKS --merge        (sequential.pairs)
#   loops         array of CHUNKS  mgps loops --chunks CHUNKS --chunk k      (first round of chunk k)
#   loops-merge   1 task           mgps loops --chunks CHUNKS --merge        (loops.pairs)
#   optimize      array of REGIONS mgps optimize --regions REGIONS --region r
#   link          1 task           mgps link --regions REGIONS               (poses.csv)
#   mosaic        array of MOSAIC_CHUNKS  mgps mosaic --chunks M --chunk k   (tile rows of part k)
#   mosaic-merge  1 task           mgps mosaic --chunks M --merge            (mosaic/)
#
# usage: scripts/slurm/map.sh --capture DIR --work DIR [options]
#   --mgps PATH          the mgps program (default build/mgps), reachable from every node
#   --chunks K           chunks of frames of features, match and loops (default 1)
#   --mosaic-chunks M    parts of the mosaic, bands of its rows of tiles (default: --chunks)
#   --regions R          regions of optimize and link (default 1; as mgps optimize --regions)
#   --cpus C             CPUs per task, passed to each stage as --threads (default 1)
#   --from STAGE         first stage to submit (default features)
#   --until STAGE        last stage to submit (default mosaic-merge)
#   --after JOBID        the first submitted job waits for this job too (afterok)
#   --logs DIR           job scripts, per-task logs and jobs.txt (default WORK/slurm)
#   --sbatch "FLAGS"     more sbatch flags for every job (partition, account, time limit)
#   --wait               block until the last job ends; then list the tasks that failed,
#                        with the commands that resubmit them, and exit non-zero if any did
#   --STAGE-flags "F"    extra flags of one stage: features, match, loops, optimize, link, mosaic
#
# A failed task is resubmitted alone: `sbatch --array=k LOGS/jobs/STAGE.sbatch` (the job
# scripts are kept), then the stages after it with `--from NEXT --after THAT_JOB`. Every stage
# is safe to rerun (outputs written to a temporary file and renamed into place). Jobs after a
# failed one are cancelled (--kill-on-invalid-dep=yes), so nothing waits forever.
set -euo pipefail

STAGES=(features features-all match match-merge loops loops-merge optimize link mosaic mosaic-merge)
MGPS=build/mgps
CAPTURE=""
WORK=""
CHUNKS=1
MOSAIC_CHUNKS=""
REGIONS=1
CPUS=1
FROM=features
UNTIL=mosaic-merge
AFTER=""
LOGS=""
SBATCH_FLAGS=""
WAIT=0
declare -A FLAGS=([features]="" [match]="" [loops]="" [optimize]="" [link]="" [mosaic]="")

die() {
  echo "slurm/map.sh: $*" >&2
  exit 2
}

while [ $# -gt 0 ]; do
  case "$1" in
    --mgps) MGPS=$2; shift 2 ;;
    --capture) CAPTURE=$2; shift 2 ;;
    --work) WORK=$2; shift 2 ;;
    --chunks) CHUNKS=$2; shift 2 ;;
    --mosaic-chunks) MOSAIC_CHUNKS=$2; shift 2 ;;
    --regions) REGIONS=$2; shift 2 ;;
    --cpus) CPUS=$2; shift 2 ;;
    --from) FROM=$2; shift 2 ;;
    --until) UNTIL=$2; shift 2 ;;
    --after) AFTER=$2; shift 2 ;;
    --logs) LOGS=$2; shift 2 ;;
    --sbatch) SBATCH_FLAGS=$2; shift 2 ;;
    --wait) WAIT=1; shift ;;
    --*-flags)
      stage=${1#--}; stage=${stage%-flags}
      [ -n "${FLAGS[$stage]+set}" ] || die "unknown option $1"
      FLAGS[$stage]=$2; shift 2 ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed -e '/^set -euo/d' -e 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done

[ -n "$CAPTURE" ] || die "--capture is required"
[ -n "$WORK" ] || die "--work is required"
MOSAIC_CHUNKS=${MOSAIC_CHUNKS:-$CHUNKS}
for n in CHUNKS MOSAIC_CHUNKS REGIONS CPUS; do
  opt=${n,,}
  [[ ${!n} =~ ^[1-9][0-9]*$ ]] || die "--${opt//_/-} must be a positive integer, got '${!n}'"
done
stage_index() {
  local k
  for k in "${!STAGES[@]}"; do [ "${STAGES[$k]}" = "$1" ] && { echo "$k"; return; }; done
  die "unknown stage '$1' (one of: ${STAGES[*]})"
}
FIRST=$(stage_index "$FROM")
LAST=$(stage_index "$UNTIL")
[ "$FIRST" -le "$LAST" ] || die "--from $FROM comes after --until $UNTIL"
command -v sbatch >/dev/null || die "sbatch not found (is this a Slurm login node? scripts/install-deps.sh installs slurm-wlm)"
[ -f "$CAPTURE/frames.csv" ] || die "$CAPTURE/frames.csv: no such file (not a capture folder)"
[ -x "$MGPS" ] || die "$MGPS: not an executable (give --mgps)"

# Absolute paths: the tasks run in the submitting folder, maybe on another node.
abs() { (mkdir -p "$1" && cd "$1" && pwd); }
CAPTURE=$(cd "$CAPTURE" && pwd)
WORK=$(abs "$WORK")
MGPS=$(cd "$(dirname "$MGPS")" && pwd)/$(basename "$MGPS")
LOGS=$(abs "${LOGS:-$WORK/slurm}")
mkdir -p "$LOGS/jobs"
IO="--capture '$CAPTURE' --work '$WORK' --threads $CPUS"

# The command of a stage (k: the array index, given as \$SLURM_ARRAY_TASK_ID).
command_of() {
  local k='"$SLURM_ARRAY_TASK_ID"'
  case "$1" in
    features) echo "'$MGPS' features $IO --chunks $CHUNKS --chunk $k ${FLAGS[features]}" ;;
    features-all) echo "'$MGPS' features $IO ${FLAGS[features]}" ;;
    match) echo "'$MGPS' match $IO --chunks $CHUNKS --chunk $k ${FLAGS[match]}" ;;
    match-merge) echo "'$MGPS' match $IO --chunks $CHUNKS --merge ${FLAGS[match]}" ;;
    loops) echo "'$MGPS' loops $IO --chunks $CHUNKS --chunk $k ${FLAGS[loops]}" ;;
    loops-merge) echo "'$MGPS' loops $IO --chunks $CHUNKS --merge ${FLAGS[loops]}" ;;
    optimize) echo "'$MGPS' optimize $IO --regions $REGIONS --region $k ${FLAGS[optimize]}" ;;
    link) echo "'$MGPS' link $IO --regions $REGIONS ${FLAGS[link]}" ;;
    mosaic) echo "'$MGPS' mosaic $IO --chunks $MOSAIC_CHUNKS --chunk $k ${FLAGS[mosaic]}" ;;
    mosaic-merge) echo "'$MGPS' mosaic $IO --chunks $MOSAIC_CHUNKS --merge ${FLAGS[mosaic]}" ;;
  esac
}
tasks_of() {
  case "$1" in
    features|match|loops) echo "$CHUNKS" ;;
    mosaic) echo "$MOSAIC_CHUNKS" ;;
    optimize) echo "$REGIONS" ;;
    *) echo 1 ;;
  esac
}

# The log of a task: STAGE-K.log for the stages that split, STAGE.log for the others.
log_of() {
  case "$1" in
    features|match|loops|optimize|mosaic) echo "$LOGS/$1-$2.log" ;;
    *) echo "$LOGS/$1.log" ;;
  esac
}

# One job script per stage, kept in LOGS/jobs so that a task can be resubmitted alone.
write_job() {
  local stage=$1 tasks output
  tasks=$(tasks_of "$stage")
  output=$(log_of "$stage" %a)
  # The logs of an earlier submission of this stage go: a log here is this submission's.
  rm -f "$LOGS/$stage.log" "$LOGS/$stage"-[0-9]*.log
  cat >"$LOGS/jobs/$stage.sbatch" <<EOF
#!/bin/bash
#SBATCH --job-name=mgps-$stage
#SBATCH --output=$output
#SBATCH --cpus-per-task=$CPUS
#SBATCH --array=0-$((tasks - 1))
#SBATCH --kill-on-invalid-dep=yes
# mgps mapping stage '$stage' ($tasks task(s)), written by scripts/slurm/map.sh.
# Resubmit one task: sbatch --array=K $LOGS/jobs/$stage.sbatch
set -euo pipefail
echo "mgps-slurm: $stage task \${SLURM_ARRAY_TASK_ID} of $tasks, job \${SLURM_JOB_ID} on \$(hostname), start \$(date +%s.%N)"
$(command_of "$stage")
echo "mgps-slurm: $stage task \${SLURM_ARRAY_TASK_ID} end \$(date +%s.%N)"
EOF
}

start_s=$(date +%s.%N)
# This submission's jobs (LOGS/jobs.txt collects every submission's: stage, job, tasks).
SUBMITTED=()
dep=$AFTER
for k in $(seq "$FIRST" "$LAST"); do
  stage=${STAGES[$k]}
  write_job "$stage"
  args=(--parsable)
  [ -n "$dep" ] && args+=("--dependency=afterok:$dep")
  # shellcheck disable=SC2206
  [ -n "$SBATCH_FLAGS" ] && args+=($SBATCH_FLAGS)
  if [ "$WAIT" -eq 1 ] && [ "$k" -eq "$LAST" ]; then
    # The last job with --wait, in the background: sbatch prints its id at once, then returns
    # when the job has ended (after the jobs before it, or cancelled with them).
    submitted=$LOGS/.submitted.$$
    : >"$submitted"
    sbatch --wait "${args[@]}" "$LOGS/jobs/$stage.sbatch" >"$submitted" &
    waiter=$!
    until [ -s "$submitted" ]; do
      kill -0 "$waiter" 2>/dev/null || break
      sleep 0.2
    done
    id=$(head -n 1 "$submitted")
    [ -n "$id" ] || { wait "$waiter" || true; die "sbatch refused the $stage job"; }
  else
    id=$(sbatch "${args[@]}" "$LOGS/jobs/$stage.sbatch")
  fi
  id=${id%%;*}
  echo "$stage $id $(tasks_of "$stage")" >>"$LOGS/jobs.txt"
  SUBMITTED+=("$stage $id $(tasks_of "$stage")")
  echo "slurm/map.sh: $stage: job $id, $(tasks_of "$stage") task(s)${dep:+, after $dep}"
  dep=$id
done
echo "slurm/map.sh: logs and job scripts in $LOGS (jobs.txt: stage, job, tasks)"
[ "$WAIT" -eq 1 ] || exit 0

# Block until the last job has ended (sbatch --wait, above); its exit status is the last job's,
# so every task is checked below.
rc=0
wait "$waiter" || true
rm -f "$submitted"
# A task's log ends with its "end" line only if its mgps command succeeded (set -e); a task
# with no log never ran (cancelled after a failed dependency). Slurm's word for it where it still
# knows the job (MinJobAge after its end).
failed=0
cancelled=0
while read -r stage id tasks; do
  declare -A state=()
  while read -r line; do
    task=$(sed -n 's/.*ArrayTaskId=\([0-9]*\).*/\1/p' <<<"$line")
    st=$(sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' <<<"$line")
    [ -n "$task" ] && [ -n "$st" ] && state[$task]=$st
  done < <(scontrol -o show job "$id" 2>/dev/null || true)
  for k in $(seq 0 $((tasks - 1))); do
    log=$(log_of "$stage" "$k")
    if grep -q "^mgps-slurm: .* end [0-9.]*$" "$log" 2>/dev/null; then continue; fi
    if [ -f "$log" ]; then
      failed=$((failed + 1))
      echo "slurm/map.sh: $stage task $k (job $id): ${state[$k]:-FAILED}" >&2
      echo "  log: $log" >&2
      tail -n 3 "$log" | sed 's/^/    /' >&2
      echo "  resubmit it: sbatch --array=$k $LOGS/jobs/$stage.sbatch" >&2
    else
      cancelled=$((cancelled + 1))
      echo "slurm/map.sh: $stage task $k (job $id): ${state[$k]:-CANCELLED} (did not run)" >&2
    fi
  done
  unset state
done < <(printf '%s\n' "${SUBMITTED[@]}")
end_s=$(date +%s.%N)
if [ "$failed" -gt 0 ] || [ "$cancelled" -gt 0 ]; then
  echo "slurm/map.sh: $failed task(s) failed, $cancelled cancelled; resubmit the failed ones, then the stages after them with --from STAGE --after JOB" >&2
  rc=1
fi
# Per stage, from the tasks' logs: tasks done, span (first start to last end) and the sum of
# the tasks' times.
printf 'slurm/map.sh: %-12s %5s %9s %9s\n' stage tasks "span s" "task s"
while read -r stage id tasks; do
  logs=()
  for k in $(seq 0 $((tasks - 1))); do
    log=$(log_of "$stage" "$k")
    [ -f "$log" ] && logs+=("$log")
  done
  if [ ${#logs[@]} -eq 0 ]; then
    printf 'slurm/map.sh: %-12s %2d/%-2d %9s %9s\n' "$stage" 0 "$tasks" - -
    continue
  fi
  awk -v stage="$stage" -v tasks="$tasks" '
    /^mgps-slurm: .* start [0-9.]+$/ { s[FILENAME] = $NF; if (first == "" || $NF < first) first = $NF }
    /^mgps-slurm: .* end [0-9.]+$/ { if (FILENAME in s) { done++; sum += $NF - s[FILENAME] }; if ($NF > last) last = $NF }
    END { if (done == 0) printf "slurm/map.sh: %-12s %2d/%-2d %9s %9s\n", stage, 0, tasks, "-", "-";
          else printf "slurm/map.sh: %-12s %2d/%-2d %9.1f %9.1f\n", stage, done, tasks, last - first, sum }' \
    "${logs[@]}"
done < <(printf '%s\n' "${SUBMITTED[@]}")
jobs=${#SUBMITTED[@]}
tasks=$(printf '%s\n' "${SUBMITTED[@]}" | awk '{s += $3} END {print s}')
first_last=$(cat "$LOGS"/*.log 2>/dev/null | awk '/^mgps-slurm: .* start [0-9.]+$/ && $NF >= t0 { if (f == "" || $NF < f) f = $NF }
  /^mgps-slurm: .* end [0-9.]+$/ && $NF >= t0 { if ($NF > l) l = $NF } END { if (f != "" && l != "") printf "%.1f", l - f }' t0="$start_s")
echo "slurm/map.sh: $jobs jobs, $tasks tasks, $(awk -v a="$start_s" -v b="$end_s" 'BEGIN {printf "%.1f", b - a}') s wall from the first submission${first_last:+ ($first_last s from the first task's start to the last one's end)}"
exit "$rc"
