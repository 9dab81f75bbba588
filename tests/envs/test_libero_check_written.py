"""Checks with h5py a LIBERO-layout file that the C++ LiberoWriter wrote in
test_libero_dataset.cpp (2 demos of 3 and 2 steps, images 64 x 72): every group, attribute and
dtype of LIBERO's layout, the chunking and compression of the images, and pixel values.
Exit code 0 = every check passed; the message says what failed.

usage: test_libero_check_written.py FILE.hdf5
"""
import json
import sys

import h5py
import numpy as np

H, W = 64, 72
OBS = {"agentview_rgb", "eye_in_hand_rgb", "gripper_states", "joint_states", "ee_states", "ee_pos",
       "ee_ori"}
LOW_DIM = {"gripper_states": 2, "joint_states": 7, "ee_states": 6, "ee_pos": 3, "ee_ori": 3}


def check(condition, message):
    if not condition:
        print("FAILED:", message)
        sys.exit(1)


def check_str_attr(attrs, name):
    check(name in attrs, "missing attribute " + name)
    check(isinstance(attrs[name], str), "attribute {} is {}, not str".format(name, type(attrs[name])))
    return attrs[name]


with h5py.File(sys.argv[1], "r") as f:
    check(list(f.keys()) == ["data"], "top level " + str(list(f.keys())))
    data = f["data"]
    a = data.attrs
    check(check_str_attr(a, "env_name") == "KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet",
          "env_name")
    problem = json.loads(check_str_attr(a, "problem_info"))
    check(problem == {"problem_name": "libero_kitchen_tabletop_manipulation",
                      "domain_name": "robosuite",
                      "language_instruction": "close the top drawer of the cabinet"},
          "problem_info " + str(problem))
    check(check_str_attr(a, "macros_image_convention") == "opencv", "macros_image_convention")
    check(check_str_attr(a, "bddl_file_name").endswith(".bddl"), "bddl_file_name")
    check(check_str_attr(a, "bddl_file_content").startswith("(define (problem"), "bddl_file_content")
    env_args = json.loads(check_str_attr(a, "env_args"))
    check(set(env_args) == {"type", "env_name", "problem_name", "bddl_file", "env_kwargs"},
          "env_args keys " + str(sorted(env_args)))
    check(env_args["type"] == 1 and env_args["env_name"] == a["env_name"] and
          env_args["bddl_file"] == a["bddl_file_name"], "env_args " + str(env_args))
    check(check_str_attr(a, "tag") == "libero-v1", "tag")
    check(int(a["num_demos"]) == 2 and np.issubdtype(type(a["num_demos"]), np.integer), "num_demos")
    check(int(a["total"]) == 5 and np.issubdtype(type(a["total"]), np.integer), "total")
    check(sorted(data.keys()) == ["demo_0", "demo_1"], "demos " + str(list(data.keys())))

    for name, n, offset in (("demo_0", 3, 0), ("demo_1", 2, 10)):
        d = data[name]
        check(set(d.keys()) == {"obs", "actions", "states", "robot_states", "rewards", "dones"},
              name + " keys " + str(sorted(d.keys())) + " (no next_obs in LIBERO)")
        check(set(d["obs"].keys()) == OBS, name + " obs keys " + str(sorted(d["obs"].keys())))
        check(int(d.attrs["num_samples"]) == n, name + " num_samples")
        check(check_str_attr(d.attrs, "model_file").startswith("<mujoco"), name + " model_file")
        init_state = d.attrs["init_state"]
        check(isinstance(init_state, np.ndarray) and init_state.dtype == np.float64 and
              init_state.shape == (10,), name + " init_state " + repr(init_state))
        states = d["states"]
        check(states.shape == (n, 10) and states.dtype == np.float64, name + " states")
        check(np.array_equal(init_state, states[0]), name + " init_state == states[0]")
        check(float(states[1, 3]) == offset + 1 + 0.03, name + " states values")
        actions = d["actions"]
        check(actions.shape == (n, 7) and actions.dtype == np.float64, name + " actions")
        check(np.all(np.abs(actions[:]) <= 1.0) and actions[0, 0] == -1.0, name + " actions values")
        for key in ("rewards", "dones"):
            check(d[key].dtype == np.uint8 and d[key].shape == (n,), name + " " + key + " dtype/shape")
            check(list(d[key][:]) == [0] * (n - 1) + [1], name + " " + key + " values")
        for key, dim in LOW_DIM.items():
            ds = d["obs"][key]
            check(ds.shape == (n, dim) and ds.dtype == np.float64, name + " obs/" + key)
        obs = d["obs"]
        check(np.array_equal(obs["ee_states"][:], np.hstack([obs["ee_pos"][:], obs["ee_ori"][:]])),
              name + " ee_states = ee_pos + ee_ori")
        robot_states = d["robot_states"]
        check(robot_states.shape == (n, 9) and robot_states.dtype == np.float64, name + " robot_states")
        quat = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # ee_ori (0, 0, pi/2)
        expected = np.hstack([obs["gripper_states"][:], obs["ee_pos"][:], np.tile(quat, (n, 1))])
        check(np.allclose(robot_states[:], expected), name + " robot_states = gripper, ee_pos, quat")
        for key in ("agentview_rgb", "eye_in_hand_rgb"):
            img = obs[key]
            check(img.shape == (n, H, W, 3) and img.dtype == np.uint8, name + " " + key + " shape")
            check(img.chunks == (1, H, W, 3), name + " " + key + " chunks " + str(img.chunks))
            check(img.compression == "gzip" and img.compression_opts == 4,
                  name + " " + key + " compression " + str(img.compression))
        for key, dim in LOW_DIM.items():
            check(obs[key].compression is None, name + " obs/" + key + " is stored raw")
        # Upright ("opencv"): row 0 is the top of the picture, the gradient's 0.
        img = obs["agentview_rgb"][:]
        t, r, c = n - 1, H - 1, 5
        check(tuple(img[t, r, c]) == (r * 4, c * 3, offset + t) and tuple(img[t, 0, 0]) == (0, 0, offset + t),
              name + " agentview pixels " + str(img[t, r, c]))
        eye = obs["eye_in_hand_rgb"][:]
        check(np.array_equal(eye, 255 - img), name + " eye_in_hand pixels")
print("h5py read the LIBERO file: OK")
