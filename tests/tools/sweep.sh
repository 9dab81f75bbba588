#!/usr/bin/env bash
# `qwm sweep` and `qwm report` end to end on the 1-D reach toy (docs/results.md, "Sweeps"): a plan
# of 2 systems x 2 seeds runs into a results store; a second sweep runs nothing; a sweep past its
# deadline checkpoints the running cell, leaves no record for it, and the next sweep resumes it;
# a run stopped by SIGTERM resumes; the report reads the store alone.
# Usage: sweep.sh <path to qwm>
set -u
qwm=$1
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }
cd "$root"  # plans name configs relative to the repository

cat >"$work/plan.yaml" <<PLAN
study: toy
tasks: [reach1d]
env_steps: [600]
minutes: [1]
systems: [configs/reach1d/rlpd.yaml, "configs/reach1d/rlpd.yaml critic.ensemble_size=2 as=rlpd-e2"]
seeds: [0, 1]
eval_points: 2
eval_episodes: 5
final_episodes: 12
checkpoint_every: 300
pairs: ["rlpd rlpd-e2"]
PLAN
sweep() { "$qwm" sweep --plan "$work/plan.yaml" --store "$work/results" --runs "$work/runs" "$@"; }

out=$(sweep --slots 2 2>&1) || fail "the first sweep failed: $out"
records=$(find "$work/results/toy" -name 's*.json' | wc -l)
[ "$records" = 4 ] || fail "4 records expected, found $records: $out"
grep -q '"episodes": 12' "$work/results/toy/reach1d/rlpd-e2/s1.json" || fail "the final evaluation is not 12 episodes"
grep -q "4 cells: 0 done before, 4 finished now, 0 failed, 0 left" <<<"$out" || fail "first summary: $out"

out=$(sweep 2>&1) || fail "the second sweep failed: $out"
grep -q "4 cells: 4 done before, 0 finished now" <<<"$out" || fail "a second sweep ran again: $out"

# A record taken out of the store, its run folder kept: the finished training is not run again,
# only its final evaluation, and the record comes back.
rm "$work/results/toy/reach1d/rlpd/s0.json"
out=$(sweep 2>&1) || fail "re-recording failed: $out"
[ -f "$work/results/toy/reach1d/rlpd/s0.json" ] || fail "the record did not come back: $out"

# A stop: SIGTERM to the sweep mid-run; the running cell checkpoints, stops and has no record.
sed -i 's/env_steps: \[600\]/env_steps: [3000]/; s/study: toy/study: long/; s/minutes: \[1\]/minutes: [10]/' "$work/plan.yaml"
"$qwm" sweep --plan "$work/plan.yaml" --store "$work/results" --runs "$work/runs" --stop-after 20m --grace 120 \
  >"$work/stop.log" 2>&1 &  # the program itself, not the shell function, gets the signal
sweep_pid=$!
for _ in $(seq 100); do [ -f "$work/runs/long/rlpd-reach1d-s0/metrics.csv" ] && break; sleep 0.2; done
sleep 2
kill -TERM "$sweep_pid"
wait "$sweep_pid" || fail "the stopped sweep failed: $(cat "$work/stop.log")"
out=$(cat "$work/stop.log")
grep -q "asked 1 running cell(s) to checkpoint and stop" <<<"$out" || fail "no stop: $out"
grep -q "stopped .*resumable" <<<"$out" || fail "the stopped cell is not resumable: $out"
[ -z "$(find "$work/results/long" -name '*.json' 2>/dev/null)" ] || fail "a stopped cell has a record"
[ -f "$work/runs/long/rlpd-reach1d-s0/checkpoints/latest.pt" ] || fail "the stopped cell has no checkpoint"
grep -q "stopped: .*checkpointed" "$work/runs/long/rlpd-reach1d-s0.log" || fail "train did not say it stopped"
# Nothing of this study is measured yet, so the estimate is the plan's 10 min a run: a 30 s
# deadline starts nothing.
out=$(sweep --stop-after 30s 2>&1) || fail "the short-deadline sweep failed: $out"
grep -q "not started .*rlpd-reach1d-s0" <<<"$out" || fail "a cell that cannot finish was started: $out"
sed -i 's/seeds: \[0, 1\]/seeds: [0]/' "$work/plan.yaml"
out=$(sweep --slots 2 2>&1) || fail "the resuming sweep failed: $out"
grep -q "2 cells: 0 done before, 2 finished now" <<<"$out" || fail "the resumed sweep did not finish: $out"

# The report, from the store alone (the run folders gone).
rm -rf "$work/runs"
sed -i 's/env_steps: \[3000\]/env_steps: [600]/; s/study: long/study: toy/; s/seeds: \[0\]/seeds: [0, 1]/' "$work/plan.yaml"
out=$("$qwm" report --plan "$work/plan.yaml" --store "$work/results" --out "$work/report.md" --figures "$work/figures" 2>&1) ||
  fail "report failed: $out"
grep -q "| rlpd | 2/2 |" "$work/report.md" || fail "the report lacks the rlpd row: $(cat "$work/report.md")"
grep -q "rlpd - rlpd-e2\*\* over 2 seeds" "$work/report.md" || fail "the report lacks the pair: $(cat "$work/report.md")"
[ -s "$work/figures/plan-reach1d.png" ] || fail "no figure named by the plan"

# Demos that are missing and cannot be made: the cell fails with the reason, the sweep exits 1.
cat >"$work/nodemos.yaml" <<PLAN
study: nodemos
tasks: [reach1d]
env_steps: [600]
minutes: [1]
systems: ["configs/reach1d/rlpd.yaml replay.offline_data=$work/elsewhere.hdf5 as=rlpd"]
seeds: [0]
PLAN
out=$("$qwm" sweep --plan "$work/nodemos.yaml" --store "$work/results" --runs "$work/runs" 2>&1) &&
  fail "a cell without its demos succeeded: $out"
grep -q "FAILED .*elsewhere.hdf5' are missing and not named data/<task>_<ph|mh>.hdf5" <<<"$out" ||
  fail "the missing demos are not named: $out"

# Bad input: one line, non-zero exit.
out=$("$qwm" sweep --plan "$work/none.yaml" 2>&1) && fail "a missing plan was accepted"
[ "$(wc -l <<<"$out")" = 1 ] || fail "a missing plan gave more than one line: $out"
out=$("$qwm" sweep --plan "$work/plan.yaml" --stop-after soon 2>&1) && fail "--stop-after soon was accepted"
grep -q "150m" <<<"$out" || fail "a bad duration's message: $out"
echo "{" >"$work/results/toy/reach1d/rlpd/s1.json"
out=$("$qwm" report --plan "$work/plan.yaml" --store "$work/results" 2>&1) && fail "a damaged record was reported"
grep -q "s1.json" <<<"$out" || fail "the damaged record is not named: $out"

[ "$failures" = 0 ] && echo "sweep ok"
exit "$failures"
