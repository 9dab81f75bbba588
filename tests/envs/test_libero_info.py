"""`qwm info` on a LIBERO-layout file written by h5py the way LIBERO does (test_libero_fixture.py):
the text and --json descriptions. Exit code 0 = every check passed.

usage: test_libero_info.py PATH_TO_QWM
"""
import json
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_libero_fixture as fixture  # noqa: E402

failures = []


def check(condition, message):
    if not condition:
        failures.append(message)
        print("FAIL:", message)


qwm = sys.argv[1]
with tempfile.TemporaryDirectory() as work:
    path = os.path.join(work, "libero_28_demo.hdf5")
    fixture.write_fixture(path)

    run = subprocess.run([qwm, "info", path], capture_output=True, text=True)
    check(run.returncode == 0, "qwm info exited {}: {}".format(run.returncode, run.stderr.strip()))
    out = run.stdout
    print(out)
    lines = out.splitlines()
    check(lines and lines[0] == "{}: layout libero, 3 demos (LIBERO expects 50), 9 samples".format(path),
          "first line: " + (lines[0] if lines else "(none)"))
    check("env_name: Libero_Kitchen_Tabletop_Manipulation" in lines, "env_name line")
    check('instruction: "{}"'.format(fixture.INSTRUCTION) in lines, "instruction line")
    check("image convention: opengl (stored upside down, flipped on read)" in lines, "convention line")
    check("demo length: min 2 mean 3.0 max 4" in lines, "length line")
    check("successful demos: 3/3" in lines, "success line")
    image_lines = [l.split() for l in lines if "_rgb" in l]
    check(["obs/agentview_rgb", "64", "x", "80", "x", "3"] in image_lines, "agentview size: " + str(image_lines))
    check(["obs/eye_in_hand_rgb", "64", "x", "80", "x", "3"] in image_lines, "eye_in_hand size")
    for key, shape in (("obs/joint_states", "[N, 7]"), ("obs/gripper_states", "[N, 2]"),
                       ("obs/ee_states", "[N, 6]"), ("obs/ee_pos", "[N, 3]"), ("obs/ee_ori", "[N, 3]"),
                       ("actions", "[N, 7]"), ("states", "[N, 20]"), ("robot_states", "[N, 9]"),
                       ("dones", "[N]")):
        check(any(l.split()[:1] == [key] and shape in l for l in lines), key + " " + shape)

    run = subprocess.run([qwm, "info", "--json", "--demos", path], capture_output=True, text=True)
    check(run.returncode == 0, "qwm info --json exited {}: {}".format(run.returncode, run.stderr.strip()))
    info = json.loads(run.stdout)
    check(info["layout"] == "libero" and info["demos"] == 3 and info["expected_demos"] == 50 and
          info["total"] == 9, "json counts " + str({k: info.get(k) for k in ("layout", "demos", "total")}))
    check(info["instruction"] == fixture.INSTRUCTION, "json instruction")
    check(info["image_convention"] == "opengl", "json image_convention")
    check(info["images"] == {"agentview_rgb": [64, 80, 3], "eye_in_hand_rgb": [64, 80, 3]},
          "json images " + str(info["images"]))
    check(info["keys"]["obs/joint_states"] == {"shape": "[N, 7]", "dtype": "float64"}, "json keys")
    check(info["keys"]["rewards"]["dtype"] == "uint8", "json rewards dtype")
    check(info["env_args"]["env_kwargs"]["camera_heights"] == 64, "json env_args")
    check([d["num_samples"] for d in info["per_demo"]] == [4, 2, 3], "json per_demo")

print("{} failed".format(len(failures)))
sys.exit(1 if failures else 0)
