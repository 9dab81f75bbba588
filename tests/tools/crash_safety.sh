#!/usr/bin/env bash
# Crash safety through the qwm program (docs/reliability.md): `qwm train`, `qwm train-wm` and
# `qwm train-vwm` are killed with SIGKILL at random moments and resumed until they finish. After
# every kill no file may be corrupt (the run resumes from it), and the finished run must equal an
# uninterrupted one: the same metrics.csv rows (timing rows aside), the same model files.
# Usage: crash_safety.sh <path to qwm> [kills per command]; QWM_CRASH_SEED picks the kill moments.
set -u
qwm=$1
kills=${2:-4}
seed=${QWM_CRASH_SEED:-$$}
RANDOM=$seed
echo "kill moments from QWM_CRASH_SEED=$seed"
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# run_killed LOG SECONDS: runs the command in `first`, kills it at a random moment within SECONDS,
# then goes on with the command in `resume` (or `first` again while nothing is checkpointed yet,
# which can_resume tells) until a run ends on its own. Sets `killed`.
run_killed() {
  local log=$1 seconds=$2 pid rc
  killed=0
  while :; do
    local command
    if can_resume; then command=("${resume[@]}"); else command=("${first[@]}"); fi
    "$qwm" --threads 1 "${command[@]}" >>"$log" 2>&1 &
    pid=$!
    if [ "$killed" -lt "$kills" ]; then
      # From 0.3 s (the program is still starting) to 0.6 of an uninterrupted run, as a resumed
      # run has less left to do.
      local moment
      moment=$(awk -v r="$RANDOM" -v s="$seconds" 'BEGIN { printf "%.1f", 0.3 + (r / 32767) * (0.6 * s - 0.3) }')
      sleep "$moment"
      if kill -9 "$pid" 2>/dev/null; then
        wait "$pid" 2>/dev/null
        killed=$((killed + 1))
        echo "  killed at $moment s"
        continue
      fi
    fi
    wait "$pid"
    rc=$?
    [ "$rc" -eq 0 ] || { fail "${command[*]} exited $rc after $killed kills: $(tail -2 "$log")"; return 1; }
    [ "$killed" -gt 0 ] || { fail "${command[*]} ended before any kill: the kill moments are too late"; return 1; }
    return 0
  done
}

no_temp_files() {  # a killed writer may leave a temp file; a finished run must not
  local left
  left=$(find "$1" -name '*.tmp*' | head -3)
  [ -z "$left" ] || fail "temp files left in $1: $left"
}

timing='^[0-9]*,(wall_seconds|updates_per_second|env_steps_per_second),'

# --- qwm train: RLPD on the reach toy, a checkpoint every 100 env steps.
train=(train --config "$root/configs/reach1d/rlpd.yaml" runs_dir="$work/runs" train.env_steps=1000
       train.start_steps=100 train.checkpoint_every=100 train.log_every=50 train.eval_every=500
       train.eval_episodes=5 train.progress=false critic.hidden_sizes=[32,32] actor.hidden_sizes=[32,32])
start=$(date +%s.%N)
"$qwm" --threads 1 "${train[@]}" name=reference >"$work/train-ref.log" 2>&1 || fail "uninterrupted train failed: $(tail -2 "$work/train-ref.log")"
train_seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
first=("${train[@]}" name=killed)
resume=(train --resume "$work/runs/killed")
can_resume() { [ -f "$work/runs/killed/checkpoints/latest.pt" ]; }
echo "train: uninterrupted run ${train_seconds} s; killing up to $kills times"
if run_killed "$work/train-killed.log" "$train_seconds"; then
  grep -Ev "$timing" "$work/runs/reference/metrics.csv" >"$work/reference.csv"
  grep -Ev "$timing" "$work/runs/killed/metrics.csv" >"$work/killed.csv"
  if cmp -s "$work/reference.csv" "$work/killed.csv"; then
    echo "ok: train killed $killed times: metrics.csv equals the uninterrupted run's ($(wc -l <"$work/killed.csv") rows)"
  else
    fail "train killed $killed times: metrics.csv differs from the uninterrupted run's:"
    diff "$work/reference.csv" "$work/killed.csv" | head -8
  fi
  no_temp_files "$work/runs/killed"
fi

# --- qwm train-wm: three Lift demos, a checkpoint every 40 steps.
"$qwm" collect --task lift --episodes 3 --seed 1 --out "$work/lift.hdf5" >/dev/null 2>&1 || fail "collect failed"
wm=(train-wm --data "$work/lift.hdf5" --steps 600 world_model.eval_every=200 world_model.checkpoint_every=40
    world_model.batch=64 "world_model.model.hidden_sizes=[64,64]")
start=$(date +%s.%N)
"$qwm" --threads 1 "${wm[@]}" --out "$work/wm-ref" >"$work/wm-ref.log" 2>&1 || fail "uninterrupted train-wm failed: $(tail -2 "$work/wm-ref.log")"
wm_seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
first=("${wm[@]}" --out "$work/wm-killed")
resume=("${wm[@]}" --out "$work/wm-killed" --resume)
can_resume() { [ -f "$work/wm-killed/checkpoint.pt" ]; }
echo "train-wm: uninterrupted run ${wm_seconds} s; killing up to $kills times"
if run_killed "$work/wm-killed.log" "$wm_seconds"; then
  cmp -s "$work/wm-ref/world_model.pt" "$work/wm-killed/world_model.pt" \
    && echo "ok: train-wm killed $killed times: world_model.pt equals the uninterrupted run's" \
    || fail "train-wm killed $killed times: world_model.pt differs from the uninterrupted run's"
  /usr/bin/python3 - "$work/wm-ref/report.json" "$work/wm-killed/report.json" <<'PY' \
    && echo "ok: train-wm report.json equals the uninterrupted run's (seconds aside)" || fail "train-wm report.json differs"
import json, sys
a, b = ({k: v for k, v in json.load(open(p)).items() if not k.endswith("seconds")} for p in sys.argv[1:])
assert a == b, (a, b)
PY
  no_temp_files "$work/wm-killed"
fi

# --- qwm train-vwm: two LIBERO demos at 32 px, a checkpoint every 5 steps of either stage.
"$qwm" collect --task libero_28 --episodes 2 --size 32 --out "$work/l28.hdf5" >/dev/null 2>&1 || fail "collect libero_28 failed"
vwm=(train-vwm --data "$work/l28.hdf5" pixel.image_size=32 video_world_model.autoencoder_steps=20
     video_world_model.steps=20 video_world_model.checkpoint_every=5 video_world_model.eval_every=0
     video_world_model.model.width=8 video_world_model.model.groups=4)
start=$(date +%s.%N)
"$qwm" --threads 1 "${vwm[@]}" --out "$work/vwm-ref" >"$work/vwm-ref.log" 2>&1 || fail "uninterrupted train-vwm failed: $(tail -2 "$work/vwm-ref.log")"
vwm_seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
first=("${vwm[@]}" --out "$work/vwm-killed")
resume=("${vwm[@]}" --out "$work/vwm-killed" --resume)
can_resume() { [ -f "$work/vwm-killed/checkpoint.pt" ]; }
echo "train-vwm: uninterrupted run ${vwm_seconds} s; killing up to $kills times"
if run_killed "$work/vwm-killed.log" "$vwm_seconds"; then
  cmp -s "$work/vwm-ref/video_world_model.pt" "$work/vwm-killed/video_world_model.pt" \
    && echo "ok: train-vwm killed $killed times: video_world_model.pt equals the uninterrupted run's" \
    || fail "train-vwm killed $killed times: video_world_model.pt differs from the uninterrupted run's"
  /usr/bin/python3 - "$work/vwm-ref/report.json" "$work/vwm-killed/report.json" <<'PY' \
    && echo "ok: train-vwm report.json equals the uninterrupted run's (seconds aside)" || fail "train-vwm report.json differs"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
a.pop("seconds"), b.pop("seconds")
assert a == b, (a, b)
PY
  no_temp_files "$work/vwm-killed"
fi

echo "$failures failed"
[ "$failures" -eq 0 ]
