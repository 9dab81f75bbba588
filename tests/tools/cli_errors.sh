#!/usr/bin/env bash
# Bad command lines must give exactly one line on stderr that starts with "qwm: error:" and a
# non-zero exit; --help must succeed. Usage: cli_errors.sh <path to qwm>
set -u
qwm=$1
failures=0

expect_error() {
  local stderr_file rc lines
  stderr_file=$(mktemp)
  "$qwm" "$@" >/dev/null 2>"$stderr_file"
  rc=$?
  lines=$(wc -l <"$stderr_file")
  if [ "$rc" -eq 0 ] || [ "$lines" -ne 1 ] || ! grep -q '^qwm: error: ' "$stderr_file"; then
    echo "FAIL: qwm $* -> exit $rc, stderr:"; cat "$stderr_file"
    failures=$((failures + 1))
  else
    echo "ok: qwm $* -> $(cat "$stderr_file")"
  fi
  rm -f "$stderr_file"
}

# As expect_error, and the message must contain PATTERN (grep -E).
expect_error_matching() {
  local pattern=$1 stderr_file
  shift
  stderr_file=$(mktemp)
  "$qwm" "$@" >/dev/null 2>"$stderr_file"
  if [ $? -eq 0 ] || [ "$(wc -l <"$stderr_file")" -ne 1 ] || ! grep -qE "^qwm: error: .*($pattern)" "$stderr_file"; then
    echo "FAIL: qwm $* -> expected one error line matching '$pattern', got:"; cat "$stderr_file"
    failures=$((failures + 1))
  else
    echo "ok: qwm $* -> $(cat "$stderr_file")"
  fi
  rm -f "$stderr_file"
}

expect_success() {
  if ! "$qwm" "$@" >/dev/null 2>&1; then
    echo "FAIL: qwm $* should succeed"; failures=$((failures + 1))
  else
    echo "ok: qwm $*"
  fi
}

expect_success --help
expect_success --version
expect_error                              # no subcommand
expect_error no-such-command
expect_error --threads 0 --help-not-an-option
expect_error --threads abc
# --device: a bad spelling, and a CUDA device this machine lacks (no GPU here; a GPU host skips it).
expect_error_matching "use cpu, cuda or cuda:N" --device gpu info --task lift
if [ -z "$(command -v nvidia-smi)" ]; then
  expect_error_matching "no CUDA device" --device cuda train --config "$(dirname "$0")/../../configs/reach1d/rlpd.yaml" \
    runs_dir="$(mktemp -d)" train.progress=false
fi
# Every registered subcommand answers --help, and rejects an unknown option with one line.
for sub in $("$qwm" --help | awk '/^Subcommands:/{on=1; next} on && NF {print $1}'); do
  expect_success "$sub" --help
  expect_error "$sub" --no-such-option
done

# plot and export: missing runs, wrong file types, unknown metrics, unwritable outputs.
scratch=$(mktemp -d)
mkdir -p "$scratch/run-s0"
printf 'env_steps,metric,value\n10,eval_success_rate,0.5\n20,eval_success_rate,0.75\n' >"$scratch/run-s0/metrics.csv"
expect_error plot --out "$scratch/curves.png"
expect_error plot "$scratch/nothing" --out "$scratch/curves.png"
expect_error plot "$scratch/run-s0" --out "$scratch/curves.jpg"
expect_error plot "$scratch/run-s0" --metric no_such_metric --out "$scratch/curves.png"
expect_error plot "$scratch/run-s0" --out "$scratch/no-such-folder/curves.png"
expect_success plot "$scratch/run-s0" --out "$scratch/curves.png"
expect_success plot "$scratch" --out "$scratch/curves.png"
expect_error export --run "$scratch/run-s0" --out "$scratch/policy.pt"
expect_error export --run "$scratch/nothing" --out "$scratch/policy.pt"
# eval --compare-search and diagnose: a folder that is no run, and options that do not combine.
expect_error eval --run "$scratch/nothing" --compare-search
expect_error eval --run "$scratch/run-s0" --compare-search --search on
expect_error eval --run "$scratch/run-s0" --variant "search.depth=0"
expect_error eval --run "$scratch/run-s0" --compare-search --video "$scratch/videos"
expect_error diagnose --run "$scratch/nothing" --out "$scratch/diagnosis"
expect_error diagnose --run "$scratch/run-s0" --out "$scratch/diagnosis" --search maybe
# Training from pixels: a Robomimic state file, a non-HDF5 file, options the pixel agent cannot
# honour, an unknown task; none of them may leave a run folder behind.
root=$(cd "$(dirname "$0")/../.." && pwd)
pixel=(train --config "$root/configs/expo-pixel/libero_28.yaml" --config "$root/configs/profiles/pixel-cpu.yaml"
       runs_dir="$scratch/runs" train.progress=false)
"$qwm" collect --task lift --episodes 1 --out "$scratch/lift.hdf5" >/dev/null 2>&1
echo "not an hdf5 file" >"$scratch/junk.hdf5"
expect_error_matching "robomimic low-dim file" "${pixel[@]}" replay.offline_data="$scratch/lift.hdf5"
expect_error_matching "not an HDF5 file" "${pixel[@]}" replay.offline_data="$scratch/junk.hdf5"
expect_error_matching "does not exist" "${pixel[@]}" replay.offline_data="$scratch/missing.hdf5"
expect_error_matching "frame_stack" "${pixel[@]}" pixel.frame_stack=9
expect_error_matching "needs a video world model" "${pixel[@]}" replay.offline_data="$scratch/missing.hdf5" search.at=eval
expect_error_matching "unknown env 'libero_3'" "${pixel[@]}" task=libero_3
expect_error_matching "image_size" "${pixel[@]}" pixel.image_size=8
[ -e "$scratch/runs" ] && { echo "FAIL: a failed pixel run left $scratch/runs behind"; failures=$((failures + 1)); }
# eval --variant takes one setting per flag: key=value words after the last --variant are overrides
# of every arm, not one more variant (CLI11's vector options would take them all).
"$qwm" train --config "$root/configs/reach1d/rlpd.yaml" train.env_steps=20 train.start_steps=10 train.eval_every=0 \
  train.eval_episodes=1 train.progress=false runs_dir="$scratch/toy" name=reach >/dev/null 2>&1
variants=$("$qwm" eval --run "$scratch/toy/reach" --episodes 1 --compare-search --variant "search.depth=0" \
  search.n=2 --json 2>/dev/null | /usr/bin/python3 -c 'import json, sys; print(len(json.load(sys.stdin)["variants"]))')
if [ "$variants" = "1" ]; then echo "ok: eval --variant X k=v -> 1 variant"
else echo "FAIL: eval --variant X k=v -> ${variants:-no JSON} variants, expected 1"; failures=$((failures + 1)); fi
# eval --video with two --camera flags: the cameras side by side in one MP4 an episode, and the
# overrides after them still overrides; --camera without --video is refused.
"$qwm" eval --run "$scratch/toy/reach" --episodes 1 --video "$scratch/videos" --camera agentview --camera agentview \
  search.n=2 >/dev/null 2>"$scratch/err" || { echo "FAIL: eval --video --camera: $(tail -1 "$scratch/err")"; failures=$((failures + 1)); }
[ -s "$scratch/videos/episode_000.mp4" ] || { echo "FAIL: eval --video wrote no episode_000.mp4"; failures=$((failures + 1)); }
expect_error eval --run "$scratch/toy/reach" --episodes 1 --camera agentview
# diagnose --tree on the toy run (world_model.kind identity needs no file): tree.json with every node
# (N 3, K 2, D 2, J 1, N_leaf 8: 1 + 3 (1 + 2 x 4 + 2 x 9) = 82) and tree.png, then its errors.
"$qwm" diagnose --run "$scratch/toy/reach" --out "$scratch/tree" --tree --step 0 world_model.kind=identity search.depth=2 \
  search.k=2 search.n=3 >/dev/null 2>"$scratch/err" || { echo "FAIL: diagnose --tree: $(tail -1 "$scratch/err")"; failures=$((failures + 1)); }
tree=$(/usr/bin/python3 -c 'import json, sys; t = json.load(open(sys.argv[1]))
print(len(t["nodes"]), t["chosen_path"][0], t["chosen_action"] == t["executed_action"])' "$scratch/tree/tree.json" 2>/dev/null)
if [ "$tree" = "82 0 True" ] && [ -s "$scratch/tree/tree.png" ]; then echo "ok: diagnose --tree -> $tree"
else echo "FAIL: diagnose --tree wrote '${tree}', expected '82 0 True' and a tree.png"; failures=$((failures + 1)); fi
toy=(--run "$scratch/toy/reach" --out "$scratch/tree")
expect_error_matching "before --step 100000" diagnose "${toy[@]}" --tree --step 100000 world_model.kind=identity
expect_error_matching "cannot take --search off" diagnose "${toy[@]}" --tree --search off
expect_error_matching "two diagnoses" diagnose "${toy[@]}" --tree --ranking
expect_error_matching "planner is mppi" diagnose "${toy[@]}" --tree search.planner=mppi world_model.kind=identity
expect_error_matching "step" diagnose "${toy[@]}" --step 3
# --checkpoint: a bad name, and a checkpoint the run did not keep (train.keep_checkpoints none).
expect_error_matching "use latest, best or eval-<env_steps>" eval --run "$scratch/toy/reach" --episodes 1 --checkpoint worst
expect_error_matching "has no checkpoint best .*it has latest" eval --run "$scratch/toy/reach" --episodes 1 --checkpoint best
expect_error_matching "use latest, best or eval-<env_steps>" export --run "$scratch/toy/reach" --out "$scratch/p.pt" --checkpoint eval-
expect_error_matching "has no checkpoint eval-20" diagnose "${toy[@]}" --episodes 1 --checkpoint eval-20
rm -rf "$scratch"

# The benches' --dtypes (compute.dtype values; docs/performance.md), in builds with the benches.
if "$qwm" bench search --help >/dev/null 2>&1; then
  for bench in update pixel search train; do
    expect_error_matching "--dtypes has 'float16': use float32 or bfloat16" bench "$bench" --dtypes float16
  done
fi

echo "$failures failed"
[ "$failures" -eq 0 ]
