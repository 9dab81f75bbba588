"""Writes a small file in Robomimic's exact low_dim_v141 layout with h5py, the way Robomimic's
own scripts (dataset_states_to_obs.py, split_train_val.py) write it.

usage: test_hdf5_robomimic_fixture.py OUT.hdf5

Values follow formulas that the C++ test recomputes:
  actions[t, j] = ((i * 1000 + t) * 7 + j) % 200 / 100 - 1   (demo index i)
  states[t, k]  = i + t / 100 + k / 10000
  obs/object[t, k] = i * 10 + t + k / 100;  next_obs/object = obs/object + 1
"""
import json
import sys

import h5py
import numpy as np

LENGTHS = {0: 5, 1: 3, 2: 4, 10: 2}  # demo_10 checks integer (not lexicographic) ordering

path = sys.argv[1]
with h5py.File(path, "w") as f:
    data = f.create_group("data")
    # Created out of order on purpose; h5py lists groups by name: demo_0, demo_1, demo_10, demo_2.
    for i in (10, 2, 0, 1):
        n = LENGTHS[i]
        t = np.arange(n)[:, None]
        ep = data.create_group("demo_{}".format(i))
        j = np.arange(7)[None, :]
        ep.create_dataset("actions", data=((i * 1000 + t) * 7 + j) % 200 / 100.0 - 1.0)
        k = np.arange(32)[None, :]
        ep.create_dataset("states", data=i + t / 100.0 + k / 10000.0)
        rewards = np.zeros(n)
        rewards[-1] = 1.0
        ep.create_dataset("rewards", data=rewards)
        dones = np.zeros(n, dtype=np.int64)
        dones[-1] = 1
        ep.create_dataset("dones", data=dones)
        ko = np.arange(10)[None, :]
        obj = i * 10 + t + ko / 100.0
        ep.create_dataset("obs/object", data=obj)
        ep.create_dataset("next_obs/object", data=obj + 1)
        for key, dim in (("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_eef_vel_ang", 3),
                         ("robot0_eef_vel_lin", 3), ("robot0_gripper_qpos", 2),
                         ("robot0_gripper_qvel", 2), ("robot0_joint_pos", 7),
                         ("robot0_joint_pos_cos", 7), ("robot0_joint_pos_sin", 7),
                         ("robot0_joint_vel", 7)):
            ep.create_dataset("obs/" + key, data=np.full((n, dim), 0.25))
            ep.create_dataset("next_obs/" + key, data=np.full((n, dim), 0.5))
        # An image key as in the image_v141 files: uint8 [N, H, W, 3], pixel = (t, row, col).
        img = np.zeros((n, 4, 6, 3), dtype=np.uint8)
        img[..., 0] = np.arange(n)[:, None, None]
        img[..., 1] = np.arange(4)[None, :, None]
        img[..., 2] = np.arange(6)[None, None, :]
        ep.create_dataset("obs/agentview_image", data=img)
        ep.attrs["num_samples"] = n  # no model_file in Robomimic's low-dim files
    data.attrs["total"] = sum(LENGTHS.values())
    env_meta = {
        "env_name": "Lift",
        "type": 1,
        "env_kwargs": {"has_renderer": False, "has_offscreen_renderer": False,
                       "ignore_done": True, "use_object_obs": True, "use_camera_obs": False,
                       "control_freq": 20, "robots": ["Panda"],
                       "controller_configs": {"type": "OSC_POSE", "kp": 150}},
    }
    data.attrs["env_args"] = json.dumps(env_meta, indent=4)
    # split_train_val.py: fixed-length byte strings (numpy dtype 'S').
    f["mask/train"] = np.array(["demo_0", "demo_10", "demo_2"], dtype="S")
    f["mask/valid"] = np.array(["demo_1"], dtype="S")
    f["mask/20_percent"] = np.array(["demo_10"], dtype="S")
    # Variable-length strings too (h5py's default for a list of str).
    f.create_dataset("mask/vlen_key", data=["demo_2", "demo_0"], dtype=h5py.string_dtype())
    f["mask/empty"] = np.array([], dtype="S1")
print("fixture written:", path)
