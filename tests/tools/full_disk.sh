#!/usr/bin/env bash
# Full disks and unwritable folders through the qwm program (docs/reliability.md). A training whose
# disk fills must stop with a one-line error naming the file, keep its last good checkpoint intact
# and resume from it once there is room again; a file-size limit (ulimit -f) and a read-only folder
# give one-line errors and leave no partial file. The tmpfs cases need root (mount); without it they
# are reported as skipped. Usage: full_disk.sh <path to qwm>
set -u
qwm=$1
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
mounts=()
cleanup() {
  for m in "${mounts[@]}"; do umount "$m" 2>/dev/null; done
  rm -rf "$work"
}
trap cleanup EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# expect_one_line_error LOG PATTERN DESCRIPTION: the last run exited non-zero ($rc) with one
# "qwm: error:" line on stderr matching PATTERN (grep -E).
expect_one_line_error() {
  if [ "$rc" -eq 0 ] || [ "$(wc -l <"$1")" -ne 1 ] || ! grep -qE "^qwm: error: .*($2)" "$1"; then
    fail "$3: exit $rc, stderr: $(head -c 600 "$1")"
  else
    echo "ok: $3 -> $(cat "$1")"
  fi
}
no_temp_files() {
  local left
  left=$(find "$1" -name '*.tmp*' 2>/dev/null | head -3)
  [ -z "$left" ] || fail "temp files left in $1: $left"
}
mount_tmpfs() {  # mount_tmpfs DIR SIZE [ro]: 0 when mounted
  mkdir -p "$1"
  mount -t tmpfs -o "size=$2${3:+,$3}" tmpfs "$1" 2>/dev/null || return 1
  mounts+=("$1")
}

train=(train --config "$root/configs/reach1d/rlpd.yaml" train.env_steps=3000 train.start_steps=100
       train.checkpoint_every=150 train.log_every=50 train.eval_every=0 train.eval_episodes=3
       train.progress=false critic.hidden_sizes=[32,32] actor.hidden_sizes=[32,32] replay.capacity=5000)

"$qwm" collect --task lift --episodes 2 --out "$work/lift.hdf5" >/dev/null 2>&1 || fail "collect failed"

# 1. The disk fills during a run: a tmpfs, filled up once the first checkpoint is there.
if mount_tmpfs "$work/disk" 8m; then
  "$qwm" --threads 1 "${train[@]}" runs_dir="$work/disk/runs" name=r >"$work/out" 2>"$work/err" &
  pid=$!
  for _ in $(seq 300); do [ -f "$work/disk/runs/r/checkpoints/latest.pt" ] && break; sleep 0.1; done
  dd if=/dev/zero of="$work/disk/filler" bs=64k 2>/dev/null  # until ENOSPC
  good=$(md5sum <"$work/disk/runs/r/checkpoints/latest.pt")
  wait "$pid"
  rc=$?
  expect_one_line_error "$work/err" "No space left on device" "train on a disk that fills"
  [ "$(md5sum <"$work/disk/runs/r/checkpoints/latest.pt")" = "$good" ] \
    && echo "ok: the last good checkpoint is unchanged" || fail "the checkpoint changed after the disk filled"
  no_temp_files "$work/disk/runs/r"
  rm -f "$work/disk/filler"
  if "$qwm" --threads 1 train --resume "$work/disk/runs/r" >/dev/null 2>"$work/err"; then
    grep -q '^3000,episodes,' "$work/disk/runs/r/metrics.csv" \
      && echo "ok: with room again the run resumes from that checkpoint and finishes" \
      || fail "the resumed run did not reach 3000 env steps"
  else
    fail "resume after freeing the disk: $(cat "$work/err")"
  fi
  # train-wm on a disk that is already full: an error, and no partial file.
  dd if=/dev/zero of="$work/disk/filler" bs=64k 2>/dev/null
  "$qwm" --threads 1 train-wm --data "$work/lift.hdf5" --out "$work/disk/wm" --steps 20 >/dev/null 2>"$work/err"
  rc=$?
  expect_one_line_error "$work/err" "disk/wm/.*No space left on device" "train-wm on a full disk"
  no_temp_files "$work/disk/wm"
  rm -f "$work/disk/filler"
else
  echo "skipped: the full-disk case needs a tmpfs mount (root)"
fi

# 2. A file-size limit below the checkpoint's size: the first checkpoint cannot be written.
(
  ulimit -f 64  # 64 KiB
  exec "$qwm" --threads 1 "${train[@]}" runs_dir="$work/runs" name=limited train.env_steps=200
) >/dev/null 2>"$work/err"
rc=$?
expect_one_line_error "$work/err" "latest.pt.*File too large" "train under ulimit -f 64"
[ -e "$work/runs/limited/checkpoints/latest.pt" ] && fail "a checkpoint was left under the file-size limit"
no_temp_files "$work/runs/limited"

(
  ulimit -f 16
  exec "$qwm" --threads 1 train-wm --data "$work/lift.hdf5" --out "$work/wm" --steps 20 world_model.checkpoint_every=0
) >/dev/null 2>"$work/err"
rc=$?
expect_one_line_error "$work/err" "File too large" "train-wm under ulimit -f 16"
[ -e "$work/wm/world_model.pt" ] && fail "train-wm left world_model.pt under the file-size limit"
no_temp_files "$work/wm"

# 3. Folders that cannot be written: a read-only mount, and a path through a file.
if mount_tmpfs "$work/readonly" 1m ro; then
  "$qwm" --threads 1 "${train[@]}" runs_dir="$work/readonly/runs" >/dev/null 2>"$work/err"
  rc=$?
  expect_one_line_error "$work/err" "Read-only file system.*readonly/runs" "train into a read-only folder"
  "$qwm" --threads 1 train-wm --data "$work/lift.hdf5" --out "$work/readonly/wm" --steps 5 >/dev/null 2>"$work/err"
  rc=$?
  expect_one_line_error "$work/err" "Read-only file system.*readonly/wm" "train-wm into a read-only folder"
else
  echo "skipped: the read-only case needs a tmpfs mount (root)"
fi
echo "a file" >"$work/file"
"$qwm" --threads 1 "${train[@]}" runs_dir="$work/file/runs" >/dev/null 2>"$work/err"
rc=$?
expect_one_line_error "$work/err" "Not a directory.*file/runs" "train with runs_dir under a file"
mkdir -p "$work/plotted-s0"
printf 'env_steps,metric,value\n10,eval_success_rate,0.5\n' >"$work/plotted-s0/metrics.csv"
"$qwm" plot "$work/plotted-s0" --out "$work/file/curves.png" >/dev/null 2>"$work/err"
rc=$?
expect_one_line_error "$work/err" "curves.png" "plot into a path under a file"

echo "$failures failed"
[ "$failures" -eq 0 ]
