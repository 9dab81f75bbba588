#!/usr/bin/env bash
# A corpus of bad inputs, each run through the qwm program: configs, command-line arguments,
# demonstration files, run checkpoints and world-model files. Every case must fail cleanly:
#   - a non-zero exit below 124 (no timeout, no signal such as a segfault or an abort);
#   - 1 to 3 lines on stderr, the first starting with "qwm: error: ", that name the offending
#     input (the file, key or option: a grep -E pattern per case);
#   - no stack trace ("Exception raised from", "frame #", "terminate called", ...);
#   - no half-written output: the run folder / world_model.pt / export file the command would have
#     written does not exist afterwards, and a run folder that was resumed is unchanged.
# The fixtures are built here, in a scratch folder: demos with `qwm collect`, broken copies with
# /usr/bin/python3 + h5py (tests/tools/bad_input_fixtures.py), checkpoints with tiny trainings.
# Every case runs under a 4 GB address-space limit (sizes that would exhaust memory must be
# refused, not attempted) and a 60 s timeout. In the sanitizer build (QWM_SANITIZED=1, set by its
# ctest) no `ulimit -v` can hold ASan's terabytes of shadow address space: the cap is ASan's own
# there, 4 GB per allocation, failing as std::bad_alloc as the address-space limit does. The
# sanitizers then write to log files, not stderr (ASan warns of every refused allocation), and an
# ASan, UBSan or LeakSanitizer error in them fails the case. Usage: bad_input.sh <path to qwm>
set -u
qwm=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
root=$(cd "$(dirname "$0")/../.." && pwd)
python=${QWM_TEST_PYTHON:-/usr/bin/python3}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
cd "$scratch" || exit 1  # relative paths in the configs (data/..., runs/...) resolve in here
failures=0
cases=0
mem_kb=4000000
case_timeout=60
memory_cap=(ulimit -v "$mem_kb")
if [ "${QWM_SANITIZED:-0}" = 1 ]; then
  memory_cap=(:)
  export ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}max_allocation_size_mb=$((mem_kb / 1000)):allocator_may_return_null=1:log_path=$scratch/sanitizer"
  export UBSAN_OPTIONS="${UBSAN_OPTIONS:+$UBSAN_OPTIONS:}log_path=$scratch/sanitizer"
fi

fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# A digest of every file under a folder: names, sizes and contents.
tree_digest() { (cd "$1" 2>/dev/null && find . -type f -print0 | sort -z | xargs -0 -r md5sum) | md5sum; }

# expect_bad [-a PATH]... [-u DIR]... LABEL PATTERN ARGS...
#   runs qwm ARGS; the stderr must match PATTERN (grep -E); every -a PATH must not exist afterwards
#   and every -u DIR must be unchanged.
expect_bad() {
  local absent=() unchanged=() digests=() label pattern rc lines why="" i p q start took
  while [ $# -gt 0 ]; do
    case $1 in
      -a) absent+=("$2"); shift 2 ;;
      -u) unchanged+=("$2"); shift 2 ;;
      *) break ;;
    esac
  done
  label=$1 pattern=$2
  shift 2
  cases=$((cases + 1))
  for p in "${unchanged[@]}"; do digests+=("$(tree_digest "$p")"); done
  start=$(date +%s%N)
  ("${memory_cap[@]}"; ulimit -c 0; exec timeout -k 5 "$case_timeout" "$qwm" "$@") >"$scratch/case.out" 2>"$scratch/case.err"
  rc=$?
  took=$(( ($(date +%s%N) - start) / 100000000 ))
  took="$((took / 10)).$((took % 10)) s"
  lines=$(awk 'END { print NR }' "$scratch/case.err")
  if [ "$rc" -eq 0 ]; then why+="; exit 0"
  elif [ "$rc" -ge 124 ]; then why+="; exit $rc (timeout or signal)"
  fi
  if [ "$lines" -eq 0 ]; then why+="; nothing on stderr"
  elif [ "$lines" -gt 3 ]; then why+="; $lines lines on stderr"
  fi
  if [ "$lines" -gt 0 ] && ! head -1 "$scratch/case.err" | grep -q '^qwm: error: '; then
    why+="; stderr does not start with 'qwm: error: '"
  fi
  if [ "$lines" -gt 0 ] && ! grep -qE -- "$pattern" "$scratch/case.err"; then
    why+="; the message does not name the input (no match for '$pattern')"
  fi
  if grep -qE 'Exception raised from|frame #[0-9]|terminate called|Segmentation fault|core dumped|Aborted|what\(\): |Sanitizer|runtime error: ' \
       "$scratch/case.err" "$scratch/case.out"; then
    why+="; a stack trace, an abort or a sanitizer report"
  fi
  for p in "${absent[@]}"; do
    for q in "$p" "$p.tmp" "$p.partial"; do [ -e "$q" ] && why+="; left ${q/#$scratch/\$scratch} behind"; done
  done
  for i in "${!unchanged[@]}"; do
    [ "$(tree_digest "${unchanged[$i]}")" = "${digests[$i]}" ] || why+="; changed ${unchanged[$i]/#$scratch/\$scratch}"
  done
  if compgen -G "$scratch/sanitizer.*" >/dev/null; then
    grep -qE 'ERROR: |runtime error|SUMMARY: ' "$scratch"/sanitizer.* && why+="; a sanitizer error: $(grep -hE 'ERROR: |runtime error' "$scratch"/sanitizer.* | head -1)"
    rm -f "$scratch"/sanitizer.*
  fi
  for p in "${absent[@]}"; do rm -rf "$p" "$p.tmp" "$p.partial"; done
  if [ -n "$why" ]; then
    fail "$label: ${why#; }"
    echo "    command: qwm ${*//$scratch/\$scratch}"
    echo "    exit $rc after $took, stderr ($lines lines):"
    head -20 "$scratch/case.err" | sed "s|$scratch|\$scratch|g; s/^/    | /"
  else
    echo "ok: $label ($took) -> $(head -1 "$scratch/case.err" | sed "s|$scratch|\$scratch|g")"
  fi
}

# ---------------------------------------------------------------------------------------------
# Fixtures. A failure here is reported and counted; the cases that need the fixture then fail too.
setup() { "$@" >"$scratch/setup.out" 2>&1 || fail "setup: ${*//$scratch/\$scratch}: $(tail -3 "$scratch/setup.out")"; }

S=$scratch
setup "$qwm" collect --task lift --episodes 3 --out "$S/lift.hdf5"
setup "$qwm" collect --task libero_28 --episodes 1 --size 32 --out "$S/l28.hdf5"
setup "$python" "$root/tests/tools/bad_input_fixtures.py" "$S/lift.hdf5" "$S/fx"
mkdir -p "$S/cfg" "$S/runs" "$S/bad-runs" "$S/wm-out" "$S/rr" "$S/wmf"

# Tiny trainings (a few seconds each): a state RLPD run, a state EXPO run, a reach1d run, a
# pixel EXPO run, and two world models. The tiny settings are a config file layered after the
# task's and the profile's, so that a bad config file layered after them still overrides them.
cat >"$S/cfg/tiny.yaml" <<EOF
train: {env_steps: 20, start_steps: 10, eval_every: 0, eval_episodes: 1, progress: false, horizon: 20, batch: 8}
critic: {hidden_sizes: [16]}
actor: {hidden_sizes: [16]}
replay: {offline_data: "$S/lift.hdf5", filter_key: ""}
EOF
cat >"$S/cfg/pixel_tiny.yaml" <<EOF
train: {env_steps: 10, start_steps: 5, eval_every: 0, eval_episodes: 1, progress: false, horizon: 10, batch: 4}
replay: {capacity: 100, offline_data: "$S/l28.hdf5"}
pixel: {image_size: 32, conv_channels: 4, conv_layers: 1}
critic: {hidden_sizes: [16]}
flow: {width: 16}
edit: {hidden_sizes: [16]}
EOF
lift=(--config "$root/configs/rlpd/lift.yaml" --config "$root/configs/profiles/cpu.yaml" --config "$S/cfg/tiny.yaml")
qwm_lift=(--config "$root/configs/qwm-rlpd/lift.yaml" --config "$root/configs/profiles/cpu.yaml"
          --config "$S/cfg/tiny.yaml")
pixel=(--config "$root/configs/expo-pixel/libero_28.yaml" --config "$root/configs/profiles/pixel-cpu.yaml"
       --config "$S/cfg/pixel_tiny.yaml")
qwm_pixel=(--config "$root/configs/qwm-expo-pixel/libero_28.yaml" --config "$root/configs/profiles/pixel-cpu.yaml"
           --config "$S/cfg/pixel_tiny.yaml")
setup "$qwm" train "${lift[@]}" runs_dir="$S/runs" name=rlpd
setup "$qwm" train "${lift[@]}" runs_dir="$S/runs" name=expo agent=expo flow.width=16 'edit.hidden_sizes=[16]'
setup "$qwm" train --config "$root/configs/reach1d/rlpd.yaml" train.env_steps=20 train.start_steps=10 \
  train.eval_episodes=1 train.progress=false runs_dir="$S/runs" name=reach
setup "$qwm" train "${pixel[@]}" runs_dir="$S/runs" name=pixel
setup "$qwm" train-wm --data "$S/lift.hdf5" --out "$S/wm" --steps 3
setup "$qwm" train-wm --data "$S/lift.hdf5" --out "$S/wm13" --steps 3 'replay.obs_keys=[robot0_eef_pos,object]'
setup "$qwm" export --run "$S/runs/rlpd" --out "$S/policy_ts.pt"

# Copies of the RLPD run whose checkpoint (or config) is broken or replaced by another file.
ckpt=checkpoints/latest.pt
run_copy() { rm -rf "$S/rr/$1"; cp -r "$S/runs/${2:-rlpd}" "$S/rr/$1"; }
run_copy truncated; head -c 50000 "$S/runs/rlpd/$ckpt" >"$S/rr/truncated/$ckpt"
run_copy expo_ckpt; cp "$S/runs/expo/$ckpt" "$S/rr/expo_ckpt/$ckpt"
run_copy reach_ckpt; cp "$S/runs/reach/$ckpt" "$S/rr/reach_ckpt/$ckpt"
run_copy pixel_ckpt; cp "$S/runs/pixel/$ckpt" "$S/rr/pixel_ckpt/$ckpt"
run_copy wm_ckpt; cp "$S/wm/world_model.pt" "$S/rr/wm_ckpt/$ckpt"
run_copy torchscript_ckpt; cp "$S/policy_ts.pt" "$S/rr/torchscript_ckpt/$ckpt"
run_copy bad_config; echo "train: [" >"$S/rr/bad_config/config.yaml"
run_copy good

# World-model files that are not a world model of this task.
head -c 20000 "$S/wm/world_model.pt" >"$S/wmf/truncated.pt"
cp "$S/runs/rlpd/$ckpt" "$S/wmf/policy.pt"
cp "$S/fx/random.hdf5" "$S/wmf/random.pt"  # 4 KiB of seeded random bytes
cp "$S/wm13/world_model.pt" "$S/wmf/other_dims.pt"

# Config files.
printf 'critic:\n  hidden_sizes: [16, 16\n' >"$S/cfg/unclosed.yaml"
head -c 300 "$S/fx/random.hdf5" >"$S/cfg/binary.yaml"
printf 'train:\n  utd: 2\ntrain:\n  utd: 3\n' >"$S/cfg/duplicate.yaml"
printf 'train:\n  utdd: 2\n' >"$S/cfg/unknown_key.yaml"
printf 'train:\n  gamma: .nan\n' >"$S/cfg/nan.yaml"
printf 'train:\n  batch: -4\n' >"$S/cfg/negative.yaml"
printf 'train:\n  env_steps: 99999999999999999999\n' >"$S/cfg/overflow.yaml"
printf 'critic:\n  hidden_sizes: [1000000000]\n' >"$S/cfg/huge_critic.yaml"
mkdir -p "$S/cfg/a_directory.yaml"

# ---------------------------------------------------------------------------------------------
# Configs. A fresh `qwm train` case would write the run folder $S/bad-runs/c<N>.
n=0
train_bad() {  # train_bad LABEL PATTERN ARGS...
  n=$((n + 1))
  expect_bad -a "$S/bad-runs/c$n" "$1" "$2" train "${lift[@]}" runs_dir="$S/bad-runs" name="c$n" "${@:3}"
}
train_bad "config: YAML syntax error"                'unclosed\.yaml'   --config "$S/cfg/unclosed.yaml"
train_bad "config: binary garbage"                   'binary\.yaml'     --config "$S/cfg/binary.yaml"
train_bad "config: duplicate key (invalid YAML)"     'duplicate\.yaml|train\.utd' --config "$S/cfg/duplicate.yaml"
train_bad "config: unknown key"                      'train\.utdd'      --config "$S/cfg/unknown_key.yaml"
train_bad "config: NaN gamma"                        'train\.gamma'     --config "$S/cfg/nan.yaml"
train_bad "config: negative batch"                   'train\.batch'     --config "$S/cfg/negative.yaml"
train_bad "config: int overflow"                     'train\.env_steps' --config "$S/cfg/overflow.yaml"
train_bad "config: 10^9-unit critic"                 'critic\.hidden_sizes' --config "$S/cfg/huge_critic.yaml"
train_bad "config: file does not exist"              'missing\.yaml'    --config "$S/cfg/missing.yaml"
train_bad "config: a directory"                      'a_directory\.yaml' --config "$S/cfg/a_directory.yaml"
expect_bad "config show: a directory"                'a_directory\.yaml' config show --config "$S/cfg/a_directory.yaml"
expect_bad -a "$S/wm-out/dir-config/world_model.pt" -a "$S/wm-out/dir-config/report.json" \
  "train-wm: a directory as --config"                'a_directory\.yaml' \
  train-wm --data "$S/lift.hdf5" --out "$S/wm-out/dir-config" --steps 3 --config "$S/cfg/a_directory.yaml"

# Sizes that would exhaust memory: to be refused up front, naming the key.
train_bad "memory: 10^9 critics"                     'critic\.ensemble_size' critic.ensemble_size=1000000000
train_bad "memory: replay.capacity 10^12"            'replay\.capacity' replay.capacity=1000000000000
train_bad "memory: train.batch 10^12"                'train\.batch'     train.batch=1000000000000
train_bad "memory: train.utd 10^12"                  'train\.utd'       train.utd=1000000000000
n=$((n + 1))
expect_bad -a "$S/bad-runs/c$n" "memory: pixel replay.capacity 10^12" 'replay\.capacity' \
  train "${pixel[@]}" runs_dir="$S/bad-runs" name="c$n" replay.capacity=1000000000000
expect_bad -a "$S/wm-out/huge/world_model.pt" -a "$S/wm-out/huge/report.json" \
  "memory: train-wm 10^9-unit world model"           'world_model\.model\.hidden_sizes' \
  train-wm --data "$S/lift.hdf5" --out "$S/wm-out/huge" --steps 3 'world_model.model.hidden_sizes=[1000000000]'
expect_bad -a "$S/wm-out/huge-batch/world_model.pt" -a "$S/wm-out/huge-batch/report.json" \
  "memory: train-wm world_model.batch 10^12"         'world_model\.batch' \
  train-wm --data "$S/lift.hdf5" --out "$S/wm-out/huge-batch" --steps 3 world_model.batch=1000000000000

# ---------------------------------------------------------------------------------------------
# Command-line arguments.
train_bad "override: no '='"                         'train\.utd'       train.utd
train_bad "override: a word for an int"              'train\.utd'       train.utd=two
train_bad "override: malformed list"                 'critic\.hidden_sizes' 'critic.hidden_sizes=[16,'
train_bad "override: unknown task"                   'lfit'             task=lfit
train_bad "override: dense reward on a task without one" 'train\.dense_reward.*can' task=can train.dense_reward=true
train_bad "override: runs_dir cannot be created"     '/proc/nope'       runs_dir=/proc/nope
expect_bad "option: --config without a value"        '--config'         train --config
expect_bad -u "$S/rr/good" "option: --resume with --config" '--resume|--config' \
  train --resume "$S/rr/good" --config "$root/configs/rlpd/lift.yaml"
expect_bad "train-wm: --data missing"                '--data'           train-wm --out "$S/wm-out/x"
expect_bad "train-wm: --steps 0"                     '--steps'          train-wm --data "$S/lift.hdf5" --out "$S/wm-out/s0" --steps 0
: >"$S/a_file"
expect_bad "train-wm: --out is a file"               'a_file'           train-wm --data "$S/lift.hdf5" --out "$S/a_file" --steps 3
expect_bad "eval: unknown override"                  'train\.utdd'      eval --run "$S/runs/rlpd" --episodes 1 train.utdd=3

# ---------------------------------------------------------------------------------------------
# Demonstration files: train (replay.offline_data), train-wm (--data) and info. Every message
# must name the file (fixtures: tests/tools/bad_input_fixtures.py).
for f in truncated empty text no_data no_obs_key nan_actions string_actions short_actions action_size \
         nan_obs obs_width empty_demo; do
  train_bad "demos: $f.hdf5 (train)"                 "$f\\.hdf5"        replay.offline_data="$S/fx/$f.hdf5"
done
train_bad "demos: filter key with no mask"           "'nope'"           replay.filter_key=nope
train_bad "demos: mask lists a missing demo"         'demo_99'          replay.offline_data="$S/fx/mask_missing_demo.hdf5" replay.filter_key=bad
train_bad "demos: mask is not strings"               'mask_not_strings\.hdf5' replay.offline_data="$S/fx/mask_not_strings.hdf5" replay.filter_key=bad
train_bad "demos: a LIBERO pixel file for task lift" 'l28\.hdf5'        replay.offline_data="$S/l28.hdf5"

wm_bad() {  # wm_bad LABEL PATTERN DATA ARGS...: must leave neither world_model.pt nor report.json
  n=$((n + 1))
  expect_bad -a "$S/wm-out/w$n/world_model.pt" -a "$S/wm-out/w$n/report.json" "$1" "$2" \
    train-wm --data "$3" --out "$S/wm-out/w$n" --steps 3 "${@:4}"
}
for f in truncated nan_obs short_actions; do
  wm_bad "demos: $f.hdf5 (train-wm)"                 "$f\\.hdf5"        "$S/fx/$f.hdf5"
done
wm_bad "train-wm: a LIBERO pixel file"               'l28\.hdf5'        "$S/l28.hdf5"
wm_bad "train-wm: filter key with no mask"           "'nope'"           "$S/lift.hdf5" replay.filter_key=nope

for f in truncated no_data mask_not_strings; do
  expect_bad "info: $f.hdf5"                         "$f\\.hdf5"        info "$S/fx/$f.hdf5"
done
expect_bad "info: a directory"                       "$S/fx"            info "$S/fx"
# The fuzz finding whose header makes libhdf5 ask for 45 TB (malloc returns NULL; one line).
h5c="$root/tests/fuzz/corpus/fuzz_libero/crash_libhdf5_H5C_protect_45tb_allocation.hdf5"
expect_bad "info: a header asking libhdf5 for 45 TB"  'crash_libhdf5_H5C_protect' info "$h5c"
expect_bad "train-vwm: a header asking libhdf5 for 45 TB" 'crash_libhdf5_H5C_protect' \
  train-vwm --data "$h5c" --out "$S/vwm-45tb" pixel.image_size=32 video_world_model.steps=2
# The fuzz finding on which libhdf5 segfaults looking up 'data' (a failed allocation it copies into):
# the metadata walk meets it in a child process first.
h5g="$root/tests/fuzz/corpus/fuzz_libero/crash_libhdf5_H5G_stab_lookup_null_copy.hdf5"
expect_bad "info: a symbol table libhdf5 segfaults on" 'crash_libhdf5_H5G_stab_lookup' info "$h5g"

# ---------------------------------------------------------------------------------------------
# Run checkpoints: train --resume (the run folder must stay as it was), eval, export, diagnose.
resume_bad() {  # resume_bad LABEL PATTERN RUN ARGS...
  expect_bad -u "$S/rr/$3" "$1" "$2" train --resume "$S/rr/$3" train.env_steps=40 "${@:4}"
}
resume_bad "resume: truncated checkpoint"            'truncated/checkpoints/latest\.pt' truncated
resume_bad "resume: an EXPO checkpoint in an RLPD run" 'expo_ckpt/checkpoints/latest\.pt' expo_ckpt
resume_bad "resume: a reach1d checkpoint in a lift run" 'reach_ckpt/checkpoints/latest\.pt' reach_ckpt
resume_bad "resume: a pixel checkpoint in a state run" 'pixel_ckpt/checkpoints/latest\.pt' pixel_ckpt
resume_bad "resume: a world_model.pt as the checkpoint" 'wm_ckpt/checkpoints/latest\.pt' wm_ckpt
resume_bad "resume: a TorchScript file as the checkpoint" 'torchscript_ckpt/checkpoints/latest\.pt' torchscript_ckpt
resume_bad "resume: broken config.yaml"              'bad_config/config\.yaml' bad_config
resume_bad "resume: other replay.obs_keys"           'replay\.obs_keys|latest\.pt' good 'replay.obs_keys=[robot0_eef_pos,object]'
resume_bad "resume: a state run as task libero_28"   'latest\.pt|task|replay\.capacity' good task=libero_28

expect_bad "eval: an EXPO checkpoint in an RLPD run" 'expo_ckpt/checkpoints/latest\.pt' eval --run "$S/rr/expo_ckpt" --episodes 1
for r in reach_ckpt; do
  expect_bad -a "$S/export-$r.pt" "export: $r"       "$r/checkpoints/latest\\.pt" export --run "$S/rr/$r" --out "$S/export-$r.pt"
done
expect_bad -a "$S/nodir" "export: --out in a missing folder" 'nodir/policy\.pt' export --run "$S/runs/rlpd" --out "$S/nodir/policy.pt"
mkdir -p "$S/export-dir"
expect_bad -a "$S/export-dir.tmp" -a "$S/export-dir.partial" "export: --out is a directory" 'export-dir' \
  export --run "$S/runs/rlpd" --out "$S/export-dir"
expect_bad -a "$S/diag-truncated" "diagnose: truncated checkpoint" 'truncated/checkpoints/latest\.pt' \
  diagnose --run "$S/rr/truncated" --out "$S/diag-truncated" --episodes 1

# ---------------------------------------------------------------------------------------------
# World-model files: world_model.path (train, eval) and video_world_model.path (pixel train).
for w in truncated policy other_dims; do
  n=$((n + 1))
  expect_bad -a "$S/bad-runs/c$n" "world model: $w.pt (train)" "wmf/$w\\.pt" \
    train "${qwm_lift[@]}" runs_dir="$S/bad-runs" name="c$n" world_model.path="$S/wmf/$w.pt"
done
expect_bad "world model: random.pt (eval --search on)" 'wmf/random\.pt' \
  eval --run "$S/runs/rlpd" --episodes 1 --search on world_model.path="$S/wmf/random.pt"
n=$((n + 1))
expect_bad -a "$S/bad-runs/c$n" "world model: a state world_model.pt as the video world model" 'wm/world_model\.pt' \
  train "${qwm_pixel[@]}" runs_dir="$S/bad-runs" name="c$n" video_world_model.path="$S/wm/world_model.pt"

# ---------------------------------------------------------------------------------------------
# Damaged archives (docs/reliability.md, "Checked archives"): every LibTorch zip is checked by
# models/zip_check.h before LibTorch parses it, so the one line names the file and its first bad
# entry. Fixtures: tests/tools/zip_fixtures.py (the fuzz reproducers of
# tests/fuzz/corpus/fuzz_checkpoint/crash_*, and copies of valid files broken in one way each).
setup "$qwm" collect --task libero_28 --episodes 2 --size 32 --out "$S/l28x2.hdf5"
vwm_tiny=(--data "$S/l28x2.hdf5" pixel.image_size=32 video_world_model.autoencoder_steps=2 video_world_model.steps=2
          video_world_model.checkpoint_every=1 video_world_model.eval_every=0 video_world_model.model.width=8
          video_world_model.model.groups=4)
setup "$qwm" train-vwm "${vwm_tiny[@]}" --out "$S/vwm"
# A LIBERO file whose demos disagree: demo_1's agentview stream at another image size (a damaged or
# merged file). Both trainings must refuse it by name, not resize and train on it.
setup "$python" -c 'import shutil, sys, h5py, numpy as np
shutil.copyfile(sys.argv[1], sys.argv[2])
with h5py.File(sys.argv[2], "r+") as f:
    obs = f["data/demo_1/obs"]
    frames = obs["agentview_rgb"].shape[0]
    del obs["agentview_rgb"]
    obs.create_dataset("agentview_rgb", data=np.zeros((frames, 16, 16, 3), np.uint8))' "$S/l28x2.hdf5" "$S/l28_disagree.hdf5"
disagree='l28_disagree\.hdf5.*demo_1/obs/agentview_rgb is uint8 \[T, 16, 16, 3\].*disagree'
expect_bad -a "$S/vwm-disagree" "data: LIBERO demos that disagree (train-vwm)" "$disagree" \
  train-vwm --data "$S/l28_disagree.hdf5" "${vwm_tiny[@]:2}" --out "$S/vwm-disagree"  # [@]:2 drops its --data
n=$((n + 1))
expect_bad -a "$S/bad-runs/c$n" "data: LIBERO demos that disagree (train)" "$disagree" \
  train "${pixel[@]}" runs_dir="$S/bad-runs" name="c$n" replay.offline_data="$S/l28_disagree.hdf5"
setup "$python" "$root/tests/tools/zip_fixtures.py" "$root/tests/fuzz/corpus/fuzz_checkpoint" "$S/runs/rlpd/$ckpt" \
  "$S/wm/world_model.pt" "$S/wm/checkpoint.pt" "$S/vwm/checkpoint.pt" "$S/zf"
for z in segv error_escapes flipped entry_4gb cdir_offset empty; do
  run_copy "zip_$z"; cp "$S/zf/$z.pt" "$S/rr/zip_$z/$ckpt"
done
damaged() { echo "$1/checkpoints/latest\\.pt' is corrupt: $2"; }  # the pattern for run $1
resume_bad "zip: fuzz reproducer, TorchScript importer SEGV"  "$(damaged zip_segv 'zip entry 20 of 90')" zip_segv
resume_bad "zip: fuzz reproducer, ErrorReport escaped"        "$(damaged zip_error_escapes "zip entry '")" zip_error_escapes
resume_bad "zip: one bit flipped in a tensor"                 "$(damaged zip_flipped "zip entry '.*CRC-32 mismatch")" zip_flipped
resume_bad "zip: an entry size of 4 GB"                       "$(damaged zip_entry_4gb "zip entry '.*4294967280 bytes")" zip_entry_4gb
resume_bad "zip: central directory offset past the end"       "$(damaged zip_cdir_offset 'its central directory')" zip_cdir_offset
resume_bad "zip: an empty checkpoint"                         "$(damaged zip_empty 'the file is empty')" zip_empty
expect_bad "zip: eval, one bit flipped"                       "$(damaged zip_flipped "zip entry '")" \
  eval --run "$S/rr/zip_flipped" --episodes 1
expect_bad -a "$S/export-zip.pt" "zip: export, fuzz reproducer" "$(damaged zip_segv 'zip entry')" \
  export --run "$S/rr/zip_segv" --out "$S/export-zip.pt"
n=$((n + 1))
expect_bad -a "$S/bad-runs/c$n" "zip: fuzz reproducer's payload in a world model (train)" \
  "zf/crafted_payload\\.pt' is corrupt: tensor data \\(a zip archive\\): zip entry 'archive/data\\.pkl'.*CRC-32" \
  train "${qwm_lift[@]}" runs_dir="$S/bad-runs" name="c$n" world_model.path="$S/zf/crafted_payload.pt"
expect_bad "zip: fuzz reproducer's payload in a world model (eval)" "zf/crafted_payload\\.pt.*zip entry 'archive/data\\.pkl'" \
  eval --run "$S/runs/rlpd" --episodes 1 --search on world_model.path="$S/zf/crafted_payload.pt"
rm -rf "$S/wmz" "$S/vwmz"; cp -r "$S/wm" "$S/wmz"; cp -r "$S/vwm" "$S/vwmz"
cp "$S/zf/wm_flipped.pt" "$S/wmz/checkpoint.pt"; cp "$S/zf/vwm_flipped.pt" "$S/vwmz/checkpoint.pt"
expect_bad -u "$S/wmz" "zip: train-wm --resume, one bit flipped" "train-wm checkpoint '.*wmz/checkpoint\\.pt' is corrupt: zip entry" \
  train-wm --data "$S/lift.hdf5" --out "$S/wmz" --steps 6 --resume
expect_bad -u "$S/vwmz" "zip: train-vwm --resume, one bit flipped" "train-vwm checkpoint '.*vwmz/checkpoint\\.pt' is corrupt: zip entry" \
  train-vwm "${vwm_tiny[@]}" video_world_model.steps=4 --out "$S/vwmz" --resume

echo "$cases cases in $SECONDS s"
echo "$failures failed"
[ "$failures" -eq 0 ]
