#!/usr/bin/env bash
# Several processes over loopback (docs/distributed.md), through the qwm program: data-parallel
# train-wm equals one process trained on the doubled batch and resumes on every rank; data-parallel
# train-vwm resumes exactly; a learner with actors resumes exactly; a rank that dies, a master that
# cannot be reached or a wrong world size end with a one-line error, not a hang.
# Usage: distributed.sh <path to qwm>
set -u
qwm=$(realpath "$1")
src=$(realpath "$(dirname "$0")/../..")
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null; rm -rf "$work"' EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }
cd "$work"

"$qwm" collect --task lift --episodes 3 --seed 1 --out lift.hdf5 >/dev/null 2>&1 || fail "collect failed"
wm=(train-wm --data lift.hdf5 world_model.eval_every=40 world_model.checkpoint_every=0 "world_model.model.hidden_sizes=[64,64]")

# Equal reports: every open-loop error and the loss, up to float summation order.
same_report() {
  /usr/bin/python3 - "$1" "$2" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
for key in ("processes", "step_seconds", "all_reduce_seconds", "gradient_buckets"):
    a.pop(key), b.pop(key)
def close(x, y):
    if isinstance(x, dict): return x.keys() == y.keys() and all(close(x[k], y[k]) for k in x)
    if isinstance(x, list): return len(x) == len(y) and all(close(u, v) for u, v in zip(x, y))
    if isinstance(x, float): return abs(x - y) <= 1e-5 * max(1.0, abs(x))
    return x == y
assert close(a, b), (a, b)
PY
}

# --- 2 ranks x 32 rows = 1 process x 64 rows.
"$qwm" launch --nproc 2 -- --threads 1 "${wm[@]}" --steps 40 world_model.batch=32 --out dp >dp.log 2>&1 || fail "2-rank train-wm failed: $(tail -2 dp.log)"
"$qwm" --threads 1 "${wm[@]}" --steps 40 world_model.batch=64 --out single >single.log 2>&1 || fail "1-process train-wm failed: $(tail -2 single.log)"
grep -q '"processes": 2' dp/report.json || fail "the 2-rank report does not say 2 processes"
same_report dp/report.json single/report.json && echo "ok: 2 ranks x 32 rows equal 1 process x 64 rows" || fail "2 ranks differ from 1 process on the doubled batch"
[ "$(ls dp | sort | tr '\n' ' ')" = "$(ls single | sort | tr '\n' ' ')" ] || fail "the 2-rank run wrote other files: $(ls dp)"

# --- Every rank resumes: 20 steps, then on to 40, equals one process doing the same on 64 rows
# (the model equals the uninterrupted one's; the loss of a report covers the steps since the last).
"$qwm" launch --nproc 2 -- --threads 1 "${wm[@]}" --steps 20 world_model.batch=32 --out resumed >resumed.log 2>&1 || fail "first half failed: $(tail -2 resumed.log)"
"$qwm" launch --nproc 2 -- --threads 1 "${wm[@]}" --steps 40 world_model.batch=32 --out resumed --resume >>resumed.log 2>&1 || fail "resume failed: $(tail -2 resumed.log)"
"$qwm" --threads 1 "${wm[@]}" --steps 20 world_model.batch=64 --out single-resumed >>single.log 2>&1 &&
  "$qwm" --threads 1 "${wm[@]}" --steps 40 world_model.batch=64 --out single-resumed --resume >>single.log 2>&1 || fail "1-process resume failed"
same_report resumed/report.json single-resumed/report.json && echo "ok: 2 ranks resumed at step 20 equal 1 process resumed there" \
  || fail "the resumed 2-rank run differs from the resumed 1-process run"

# The environment of a rank started by hand: env $(rank_env RANK WORLD_SIZE PORT TIMEOUT_S) qwm ...
# Below Linux's ephemeral range (32768 up), where Gloo's own connections take their ports.
port=$(( 20000 + RANDOM % 10000 ))
rank_env() { echo "RANK=$1 WORLD_SIZE=$2 MASTER_ADDR=127.0.0.1 MASTER_PORT=$3 QWM_DIST_TIMEOUT_S=$4"; }
one_line() {  # LOG WHAT: exactly one line, an error naming WHAT
  [ "$(wc -l <"$1")" -eq 1 ] && grep -q "^qwm: error: .*$2" "$1" || fail "expected one error line naming '$2', got: $(head -3 "$1")"
}

# --- A rank that dies: the survivor stops with an error within the timeout.
env $(rank_env 0 2 $port 10) "$qwm" --threads 1 "${wm[@]}" --steps 10000000 world_model.batch=32 --out killed >killed0.log 2>&1 &
survivor=$!
env $(rank_env 1 2 $port 10) "$qwm" --threads 1 "${wm[@]}" --steps 10000000 world_model.batch=32 --out killed >killed1.log 2>&1 &
victim=$!
sleep 4
kill -9 $victim 2>/dev/null || fail "rank 1 ended before it was killed: $(tail -2 killed1.log)"
start=$(date +%s)
wait $survivor
rc=$?
took=$(( $(date +%s) - start ))
[ "$rc" -ne 0 ] || fail "rank 0 went on after rank 1 died"
[ "$took" -le 20 ] || fail "rank 0 took $took s to notice rank 1's death (timeout 10 s)"
# Its progress lines, then the error as the last line, with no trace.
tail -1 killed0.log | grep -q "^qwm: error: rank 0: " && ! grep -q "frame #" killed0.log \
  || fail "rank 0's log does not end in a one-line error: $(tail -3 killed0.log)"
echo "ok: rank 0 stopped $took s after rank 1 was killed: $(tail -1 killed0.log)"

# --- No master: one line within the timeout.
env $(rank_env 1 2 $((port + 1)) 2) "$qwm" "${wm[@]}" --steps 5 --out nomaster >nomaster.log 2>&1 && fail "rank 1 ran without a master"
one_line nomaster.log "MASTER_ADDR:MASTER_PORT"
# --- Wrong world sizes: a rank outside it, and two processes that disagree.
env $(rank_env 2 2 $port 2) "$qwm" "${wm[@]}" --steps 5 --out badrank >badrank.log 2>&1 && fail "RANK=2 of 2 ran"
one_line badrank.log "RANK"
env $(rank_env 0 2 $((port + 2)) 10) "$qwm" "${wm[@]}" --steps 5 --out mismatch >mismatch0.log 2>&1 &
first=$!
env $(rank_env 1 3 $((port + 2)) 10) "$qwm" "${wm[@]}" --steps 5 --out mismatch >mismatch1.log 2>&1 && fail "a rank with WORLD_SIZE 3 joined a world of 2"
wait $first && fail "rank 0 ran beside a rank of another world size"
one_line mismatch1.log "WORLD_SIZE"
# --- Commands that run as one process refuse a world; launch needs a command.
WORLD_SIZE=2 "$qwm" eval --run /nonexistent >refused.log 2>&1 && fail "qwm eval ran with WORLD_SIZE=2"
one_line refused.log "WORLD_SIZE=2"
"$qwm" launch --nproc 2 >nocommand.log 2>&1 && fail "launch ran without a command"
grep -q "command" nocommand.log || fail "launch without a command: $(cat nocommand.log)"

# --- Data-parallel train-vwm: each rank trains on its shard of 4 LIBERO demos (rank 0 also holds the
# held-out one); a 2-rank run cut at a checkpoint and resumed writes the uninterrupted run's report.
"$qwm" collect --task libero_28 --episodes 4 --size 32 --out l28.hdf5 >/dev/null 2>&1 || fail "collect libero_28 failed"
vwm=(--threads 1 train-vwm --data l28.hdf5 pixel.image_size=32 video_world_model.autoencoder_steps=4
     video_world_model.checkpoint_every=2 video_world_model.model.width=8 video_world_model.model.groups=4)
"$qwm" launch --nproc 2 -- "${vwm[@]}" --steps 4 --out vwm-whole >vwm.log 2>&1 || fail "2-rank train-vwm failed: $(tail -2 vwm.log)"
"$qwm" launch --nproc 2 -- "${vwm[@]}" --steps 2 --out vwm-cut >>vwm.log 2>&1 &&
  "$qwm" launch --nproc 2 -- --threads 1 train-vwm --data l28.hdf5 --out vwm-cut --resume --steps 4 >>vwm.log 2>&1 \
  || fail "cut or resumed 2-rank train-vwm failed: $(tail -2 vwm.log)"
for f in video_world_model.pt report.json predictions.png rollout.mp4; do
  [ -s "vwm-whole/$f" ] || fail "2-rank train-vwm did not write $f"
done
/usr/bin/python3 - vwm-whole/report.json vwm-cut/report.json <<'PY' && echo "ok: 2-rank train-vwm resumed at step 2 writes the uninterrupted run's report" \
  || fail "the resumed 2-rank train-vwm report differs from the uninterrupted one"
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
assert a["train_demos"] == 3 and a["validation_demos"] == 1 and a["steps"] == 4, a
for r in (a, b): r.pop("seconds")
assert a == b, (a, b)
PY

# --- Online training, a learner and 2 actors (qwm/actor_learner.h): a run cut at its checkpoint
# and resumed writes the metrics of the uninterrupted one; a dead actor stops the learner.
toy=(--threads 1 train --config "$src/configs/reach1d/rlpd.yaml" runs_dir=runs train.num_envs=2 train.eval_every=300
     train.eval_episodes=4 train.checkpoint_every=300 train.progress=false)
"$qwm" launch --nproc 3 -- "${toy[@]}" name=whole train.env_steps=600 >whole.log 2>&1 || fail "3-process train failed: $(tail -2 whole.log)"
"$qwm" launch --nproc 3 -- "${toy[@]}" name=cut train.env_steps=300 >cut.log 2>&1 &&
  "$qwm" launch --nproc 3 -- --threads 1 train --resume runs/cut train.env_steps=600 >>cut.log 2>&1 || fail "cut or resumed train failed: $(tail -2 cut.log)"
steady() { grep -v "wall_seconds\|per_second" "$1"; }
if [ -s runs/whole/metrics.csv ] && diff <(steady runs/whole/metrics.csv) <(steady runs/cut/metrics.csv) >/dev/null; then
  echo "ok: a learner and 2 actors resumed at step 300 write the uninterrupted run's metrics"
else
  fail "the resumed 3-process run's metrics differ from the uninterrupted one's"
fi
"$qwm" launch --nproc 2 -- --threads 1 train --resume runs/cut train.env_steps=900 >worlds.log 2>&1 && fail "a 3-process run resumed on 2"
grep -q "resume it with WORLD_SIZE=3" worlds.log || fail "resuming on another world size: $(tail -2 worlds.log)"

env $(rank_env 0 2 $((port + 3)) 10) "$qwm" "${toy[@]}" name=killed train.env_steps=100000000 >learner.log 2>&1 &
learner=$!
env $(rank_env 1 2 $((port + 3)) 10) "$qwm" "${toy[@]}" name=killed train.env_steps=100000000 >actor.log 2>&1 &
actor=$!
sleep 4
kill -9 $actor 2>/dev/null || fail "the actor ended before it was killed: $(tail -2 actor.log)"
wait $learner && fail "the learner went on after its actor died"
tail -1 learner.log | grep -q "^qwm: error: rank 0: " && ! grep -q "frame #" learner.log \
  && echo "ok: the learner stopped when its actor was killed: $(tail -1 learner.log)" \
  || fail "the learner's log does not end in a one-line error: $(tail -3 learner.log)"

echo "$failures failed"
[ "$failures" -eq 0 ]
