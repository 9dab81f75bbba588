"""Checks with h5py (Robomimic's own reader library) a file that the C++ DatasetWriter wrote in
test_hdf5_dataset.cpp. Exit code 0 = every check passed; the message says what failed.

usage: test_hdf5_check_written.py FILE.hdf5
"""
import json
import sys

import h5py
import numpy as np


def check(condition, message):
    if not condition:
        print("FAILED:", message)
        sys.exit(1)


with h5py.File(sys.argv[1], "r") as f:
    data = f["data"]
    check(int(data.attrs["total"]) == 3 + 2, "total")
    env = json.loads(data.attrs["env_args"])
    check(env["env_name"] == "Lift" and env["type"] == 1, "env_args " + str(env))
    check(sorted(data.keys()) == ["demo_0", "demo_1"], "demos " + str(list(data.keys())))
    d0 = data["demo_0"]
    check(int(d0.attrs["num_samples"]) == 3, "num_samples")
    check(d0.attrs["model_file"].startswith("<mujoco"), "model_file")
    check(d0["actions"].shape == (3, 7) and d0["actions"].dtype == np.float64, "actions")
    check(np.allclose(d0["actions"][1], np.linspace(-1, 1, 7)), "actions values")
    check(d0["states"].shape == (3, 4), "states shape")
    check(float(d0["states"][2, 3]) == 2.3, "states values")
    check(list(d0["rewards"][:]) == [0, 0, 1], "rewards")
    check(list(d0["dones"][:]) == [0, 0, 1], "dones")
    img = d0["obs/agentview_image"]
    check(img.shape == (3, 2, 5, 3) and img.dtype == np.uint8, "image shape/dtype")
    check(int(img[2, 1, 4, 0]) == 2 and int(img[2, 1, 4, 1]) == 1 and int(img[2, 1, 4, 2]) == 4,
          "image pixel values")
    check(np.allclose(d0["next_obs/object"][:, 0], [1, 2, 3]), "next_obs")
    masks = {k: [s.decode() for s in f["mask"][k][:]] for k in f["mask"].keys()}
    check(masks["train"] == ["demo_0"] and masks["valid"] == ["demo_1"], "masks " + str(masks))
    check(f["mask/train"].dtype.kind == "S", "masks must be fixed-length byte strings")
print("h5py read the file: OK")
