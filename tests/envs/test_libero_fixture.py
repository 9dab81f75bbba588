"""Writes a small file in LIBERO's HDF5 layout with h5py, the way LIBERO's
scripts/create_dataset.py writes it: images upside down (robosuite's "opengl" convention, recorded
in data.attrs["macros_image_convention"]), not chunked, rewards and dones uint8, no next_obs group
and no "tag" attribute.

usage: test_libero_fixture.py OUT.hdf5

Values follow formulas that the C++ test (test_libero_dataset.cpp) and test_libero_info.py
recompute, for demo i and step t:
  agentview_rgb upright pixel (t, r, c)   = (r * 3, c * 2, 10 * i + t)
  eye_in_hand_rgb upright pixel (t, r, c) = (255 - r * 3, c, t)
  joint_states[t, j] = i + 0.1 t + j / 100;  ee_pos[t] = (t, 0.5, i / 2);  ee_ori[t] = (0, 0, t / 8)
  states[t, k] = i + t / 100 + k / 1000;  actions[t, j] = (j - 3) / 4 except actions[:, 6] = 1
"""
import json
import sys

import h5py
import numpy as np

LENGTHS = {0: 4, 1: 2, 2: 3}
HEIGHT, WIDTH = 64, 80  # not square, so that a height / width swap shows
INSTRUCTION = "put the black bowl in the top drawer of the cabinet"
ENV_NAME = "Libero_Kitchen_Tabletop_Manipulation"
BDDL = "libero/libero/bddl_files/libero_90/KITCHEN_SCENE10_put_the_black_bowl_in_the_top_drawer_of_the_cabinet.bddl"


def upright_images(i, n):
    r = np.arange(HEIGHT)[None, :, None]
    c = np.arange(WIDTH)[None, None, :]
    t = np.arange(n)[:, None, None]
    shape = (n, HEIGHT, WIDTH)
    agentview = np.stack([np.broadcast_to(r * 3, shape), np.broadcast_to(c * 2, shape),
                          np.broadcast_to(10 * i + t, shape)], axis=-1).astype(np.uint8)
    eye = np.stack([np.broadcast_to(255 - r * 3, shape), np.broadcast_to(c, shape),
                    np.broadcast_to(t, shape)], axis=-1).astype(np.uint8)
    return agentview, eye


def axisangle2quat(vec):  # robosuite.utils.transform_utils.axisangle2quat
    angle = np.linalg.norm(vec)
    if np.isclose(angle, 0.0):
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.concatenate([vec / angle * np.sin(angle / 2.0), [np.cos(angle / 2.0)]])


def write_fixture(path):
    with h5py.File(path, "w") as f:
        grp = f.create_group("data")
        grp.attrs["env_name"] = ENV_NAME
        grp.attrs["problem_info"] = json.dumps({
            "domain_name": "robosuite",
            "problem_name": "libero_kitchen_tabletop_manipulation",
            "language_instruction": INSTRUCTION})
        grp.attrs["macros_image_convention"] = "opengl"
        grp.attrs["bddl_file_name"] = BDDL
        grp.attrs["bddl_file_content"] = "(define (problem LIBERO_Kitchen_Tabletop_Manipulation)\n)\n"
        env_kwargs = {"robots": ["Panda"], "controller_configs": {"type": "OSC_POSE"},
                      "camera_heights": HEIGHT, "camera_widths": WIDTH, "control_freq": 20,
                      "camera_names": ["robot0_eye_in_hand", "agentview"], "bddl_file_name": BDDL}
        grp.attrs["env_args"] = json.dumps({
            "type": 1, "env_name": ENV_NAME,
            "problem_name": "libero_kitchen_tabletop_manipulation", "bddl_file": BDDL,
            "env_kwargs": env_kwargs})
        total = 0
        for i, n in LENGTHS.items():
            t = np.arange(n)[:, None]
            agentview, eye = upright_images(i, n)
            gripper = np.hstack([0.04 - 0.001 * t, -0.04 + 0.001 * t])
            joints = i + 0.1 * t + np.arange(7)[None, :] / 100.0
            ee_pos = np.hstack([t * 1.0, np.full((n, 1), 0.5), np.full((n, 1), i / 2.0)])
            ee_ori = np.hstack([np.zeros((n, 2)), t / 8.0])
            ee_states = np.hstack([ee_pos, ee_ori])
            states = i + t / 100.0 + np.arange(20)[None, :] / 1000.0
            actions = np.tile((np.arange(7) - 3) / 4.0, (n, 1))
            actions[:, 6] = 1.0
            robot_states = np.stack([np.concatenate([gripper[k], ee_pos[k], axisangle2quat(ee_ori[k])])
                                     for k in range(n)])
            dones = np.zeros(n).astype(np.uint8)
            dones[-1] = 1
            rewards = np.zeros(n).astype(np.uint8)
            rewards[-1] = 1

            ep = grp.create_group("demo_{}".format(i))
            obs = ep.create_group("obs")
            obs.create_dataset("gripper_states", data=gripper)
            obs.create_dataset("joint_states", data=joints)
            obs.create_dataset("ee_states", data=ee_states)
            obs.create_dataset("ee_pos", data=ee_states[:, :3])
            obs.create_dataset("ee_ori", data=ee_states[:, 3:])
            # Upside down, as robosuite renders with the opengl convention.
            obs.create_dataset("agentview_rgb", data=agentview[:, ::-1])
            obs.create_dataset("eye_in_hand_rgb", data=eye[:, ::-1])
            ep.create_dataset("actions", data=actions)
            ep.create_dataset("states", data=states)
            ep.create_dataset("robot_states", data=robot_states)
            ep.create_dataset("rewards", data=rewards)
            ep.create_dataset("dones", data=dones)
            ep.attrs["num_samples"] = n
            ep.attrs["model_file"] = '<mujoco model="base">\n  <worldbody/>\n</mujoco>\n'
            ep.attrs["init_state"] = states[0]
            total += n
        grp.attrs["num_demos"] = len(LENGTHS)
        grp.attrs["total"] = total


if __name__ == "__main__":
    write_fixture(sys.argv[1])
    print("fixture written:", sys.argv[1])
