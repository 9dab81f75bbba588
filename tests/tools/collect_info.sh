#!/usr/bin/env bash
# End to end through the qwm program: collect two Lift demos, read them back with `qwm info`,
# render a scene picture with `qwm render`, play demos back with `qwm playback`, add filter keys with `qwm dataset mask`, and check that bad inputs give one-line errors. Usage: collect_info.sh <path to qwm>
set -u
qwm=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

"$qwm" collect --task lift --quality ph --episodes 2 --seed 3 --out "$work/lift.hdf5" 2>"$work/collect.err" \
  || fail "collect exited non-zero: $(tail -1 "$work/collect.err")"
[ -f "$work/lift.hdf5" ] || fail "collect wrote no file"
ls "$work" | grep -q partial && fail "collect left a partial file"

"$qwm" info "$work/lift.hdf5" >"$work/info.out" 2>&1 || fail "info exited non-zero"
grep -q "2 demos" "$work/info.out" || fail "info does not report 2 demos: $(head -1 "$work/info.out")"
grep -q "obs/object *\[N, 10\]" "$work/info.out" || fail "info does not show obs/object [N, 10]"

# qwm render: a PNG of the requested size (IHDR width and height are bytes 17-24, big endian).
"$qwm" render --task lift --camera robot0_eye_in_hand --size 96 --height 64 --fast --out "$work/lift.png" >/dev/null 2>"$work/render.err" \
  || fail "render exited non-zero: $(tail -1 "$work/render.err")"
[ "$(head -c 4 "$work/lift.png" | tail -c 3)" = "PNG" ] || fail "render did not write a PNG"
[ "$(od -An -tu1 -j16 -N8 "$work/lift.png" | tr -s ' ')" = " 0 0 0 96 0 0 0 64" ] || fail "render PNG is not 96 x 64"

# qwm dataset mask: a filter key added in place, read back by qwm and by h5py as robomimic would.
"$qwm" dataset mask --data "$work/lift.hdf5" --name 1_demos --first 1 >/dev/null 2>"$work/err" || fail "dataset mask: $(cat "$work/err")"
"$qwm" dataset mask --data "$work/lift.hdf5" --name picked --demos 1,demo_0 >/dev/null 2>"$work/err" || fail "dataset mask --demos: $(cat "$work/err")"
"$qwm" dataset mask --data "$work/lift.hdf5" --name picked --demos 1 --replace >/dev/null 2>"$work/err" || fail "dataset mask --replace: $(cat "$work/err")"
/usr/bin/python3 - "$work/lift.hdf5" <<'PY' || fail "h5py check of the filter keys"
import sys, h5py
m = h5py.File(sys.argv[1], "r")["mask"]
assert [x.decode() for x in m["1_demos"][:]] == ["demo_0"], m["1_demos"][:]
assert [x.decode() for x in m["picked"][:]] == ["demo_1"], m["picked"][:]
assert "train" in m and "valid" in m  # the keys collect wrote are still there
PY

# qwm playback: a demo re-rendered from its states in its own scene (model_file), one H.264 frame
# a state; and a LIBERO demo's stored frames, both cameras side by side.
frames_of() { /usr/bin/python3 -c "import h5py, sys; print(h5py.File(sys.argv[1], 'r')['data/demo_' + sys.argv[2] + '/actions'].shape[0])" "$@"; }
check_playback() {  # <file> <demo> <qwm playback arguments...>
  local file=$1 demo=$2; shift 2
  "$qwm" playback --data "$file" --demo "$demo" --out "$work/playback.mp4" "$@" >"$work/pb.out" 2>"$work/pb.err" \
    || fail "playback $* exited non-zero: $(tail -1 "$work/pb.err")"
  [ -s "$work/pb.err" ] && fail "playback $* said: $(cat "$work/pb.err")"  # e.g. a model_file that did not compile
  grep -q "($(frames_of "$file" "$demo") frames of" "$work/pb.out" || fail "playback $*: not one frame a step: $(cat "$work/pb.out")"
  grep -qa avc1 "$work/playback.mp4" || fail "playback $*: not H.264"
}
check_playback "$work/lift.hdf5" 1 --size 64 --camera agentview --camera robot0_eye_in_hand

# A pixel task writes LIBERO's layout with both cameras at the requested size, readable by h5py.
"$qwm" collect --task libero_28 --episodes 2 --size 64 --out "$work/l28.hdf5" 2>"$work/collect.err" >/dev/null \
  || fail "collect libero_28 exited non-zero: $(tail -1 "$work/collect.err")"
"$qwm" info "$work/l28.hdf5" >"$work/info.out" 2>&1 || fail "info on the LIBERO file exited non-zero"
grep -q "layout libero" "$work/info.out" || fail "info does not say layout libero: $(head -1 "$work/info.out")"
grep -q 'instruction: "close the top drawer of the cabinet"' "$work/info.out" || fail "info lacks the instruction"
/usr/bin/python3 - "$work/l28.hdf5" <<'PY' || fail "h5py check of the collected LIBERO file"
import json, sys, h5py
f = h5py.File(sys.argv[1], "r")
d = f["data"]
assert json.loads(d.attrs["problem_info"])["language_instruction"] == "close the top drawer of the cabinet"
assert d.attrs["macros_image_convention"] == "opencv"
demo = d["demo_0"]
assert "next_obs" not in demo
assert demo["obs/agentview_rgb"].shape[1:] == (64, 64, 3) and demo["obs/eye_in_hand_rgb"].dtype == "uint8"
assert demo["obs/joint_states"].shape[1] == 7 and demo["actions"].shape[1] == 7
assert demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0 and demo["rewards"][-1] == 1
PY

check_playback "$work/l28.hdf5" 0 --frames stored --camera agentview --camera robot0_eye_in_hand
check_playback "$work/l28.hdf5" 1 --size 32

# train-vwm on those two demos (one held out), a few steps at 32 px: every output, then a resume.
vwm=(train-vwm --data "$work/l28.hdf5" --out "$work/vwm" pixel.image_size=32 video_world_model.autoencoder_steps=3
     video_world_model.steps=2 video_world_model.model.width=8 video_world_model.model.groups=4)
"$qwm" --threads 1 "${vwm[@]}" >"$work/vwm.out" 2>"$work/vwm.err" || fail "train-vwm exited non-zero: $(tail -1 "$work/vwm.err")"
for f in video_world_model.pt checkpoint.pt config.yaml report.json predictions.png rollout.mp4; do
  [ -s "$work/vwm/$f" ] || fail "train-vwm did not write $f"
done
"$qwm" "${vwm[@]}" >/dev/null 2>"$work/err" && fail "a second train-vwm into the same folder did not refuse"
grep -q "pass --resume" "$work/err" || fail "train-vwm into a used folder: $(cat "$work/err")"
"$qwm" --threads 1 train-vwm --data "$work/l28.hdf5" --out "$work/vwm" --resume --steps 4 >/dev/null 2>"$work/vwm.err" \
  || fail "train-vwm --resume exited non-zero: $(tail -1 "$work/vwm.err")"
/usr/bin/python3 - "$work/vwm/report.json" <<'PY' || fail "train-vwm report.json"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["steps"] == 4 and r["autoencoder_steps"] == 3, r
assert sorted(r["streams"]) == ["agentview", "eye_in_hand"], r["streams"].keys()
for s in r["streams"].values():
    for key in ("psnr", "copy_psnr", "ssim", "copy_ssim"):
        assert sorted(s[key]) == ["1", "2", "4"], (key, s[key])
assert sorted(r["proprio_mse"]) == ["1", "2", "4"] and r["seconds"] > 0
PY

echo "not an hdf5 file" >"$work/junk.hdf5"
for args in "info $work/junk.hdf5" "info $work/missing.hdf5" \
            "collect --task lfit --quality ph --episodes 1 --out $work/x.hdf5" \
            "collect --task lift --quality best --episodes 1 --out $work/x.hdf5" \
            "collect --task libero_28 --images agentview --episodes 1 --out $work/x.hdf5" \
            "collect --task libero_3 --episodes 1 --out $work/x.hdf5" \
            "render --task lfit --out $work/x.png" "render --task lift --camera nope --out $work/x.png" \
            "render --task lift --out $work/no-such-folder/x.png" \
            "dataset mask --data $work/lift.hdf5 --name 1_demos --first 1" \
            "dataset mask --data $work/lift.hdf5 --name more --first 5" "dataset mask --data $work/lift.hdf5 --name x --demos 9" \
            "dataset mask --data $work/lift.hdf5 --name a/b --first 1" "dataset mask --data $work/junk.hdf5 --name x --first 1" \
            "dataset mask --data $work/lift.hdf5 --name x" \
            "playback --data $work/lift.hdf5 --demo 7 --out $work/x.mp4" "playback --data $work/junk.hdf5 --demo 0 --out $work/x.mp4" \
            "playback --data $work/lift.hdf5 --demo 0 --frames stored --out $work/x.mp4" \
            "playback --data $work/lift.hdf5 --demo 0 --camera nope --out $work/x.mp4" \
            "playback --data $work/l28.hdf5 --demo 0 --frames stored --camera frontview --out $work/x.mp4" \
            "train-vwm --data $work/junk.hdf5 --out $work/v2" "train-vwm --data $work/missing.hdf5 --out $work/v2" \
            "train-vwm --data $work/l28.hdf5 --out $work/v3 --resume" \
            "train-vwm --data $work/l28.hdf5 --out $work/v4 video_world_model.model.sampling_steps=9"; do
  # shellcheck disable=SC2086
  "$qwm" $args >/dev/null 2>"$work/err"
  rc=$?
  if [ "$rc" -eq 0 ] || [ "$(wc -l <"$work/err")" -ne 1 ] || ! grep -q '^qwm: error: ' "$work/err"; then
    fail "qwm $args -> exit $rc, stderr: $(cat "$work/err")"
  else
    echo "ok: qwm $args -> $(cat "$work/err")"
  fi
done

echo "$failures failed"
[ "$failures" -eq 0 ]
