"""Writes the bad demonstration files of tests/tools/bad_input.sh, each a copy of a valid file
that `qwm collect` wrote, broken in one way.

usage: bad_input_fixtures.py GOOD_ROBOMIMIC.hdf5 OUT_DIR

OUT_DIR receives (the names are what bad_input.sh passes to qwm):
  truncated.hdf5        the first half of the good file's bytes
  empty.hdf5            zero bytes
  text.hdf5             a line of text
  random.hdf5           4 KiB of random bytes
  no_data.hdf5          an HDF5 file without the /data group
  no_demos.hdf5         /data with no demo in it
  no_obs_key.hdf5       obs/object removed from every demo
  nan_actions.hdf5      one NaN in demo_0's actions
  inf_actions.hdf5      one +inf in demo_0's actions
  string_actions.hdf5   demo_0's actions a dataset of strings
  short_actions.hdf5    demo_0 with one action fewer than observations
  action_size.hdf5      actions of width 6 (Lift's are 7)
  nan_obs.hdf5          one NaN in demo_0's obs/object
  nan_next_obs.hdf5     one NaN in demo_0's next_obs/object
  obs_width.hdf5        obs/object of width 9 in demo_1 only (the others have 10)
  empty_demo.hdf5       demo_0 with zero steps
  mask_missing_demo.hdf5  mask/bad lists demo_0 and demo_99 (no such demo)
  mask_not_strings.hdf5   mask/bad is an array of floats
"""
import os
import shutil
import sys

import h5py
import numpy as np

good, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)


def path(name):
    return os.path.join(out, name)


def copy(name):
    shutil.copyfile(good, path(name))
    return h5py.File(path(name), "r+")


def replace(group, key, data, **kwargs):
    del group[key]
    group.create_dataset(key, data=data, **kwargs)


with open(good, "rb") as f:
    blob = f.read()
with open(path("truncated.hdf5"), "wb") as f:
    f.write(blob[: len(blob) // 2])
open(path("empty.hdf5"), "wb").close()
with open(path("text.hdf5"), "w") as f:
    f.write("demo_0,actions\n1,2,3\n")
with open(path("random.hdf5"), "wb") as f:
    f.write(np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes())

with h5py.File(path("no_data.hdf5"), "w") as f:
    f.create_group("demos").create_dataset("actions", data=np.zeros((3, 7)))

with copy("no_demos.hdf5") as f:
    for name in list(f["data"].keys()):
        del f["data"][name]
    f["data"].attrs["total"] = 0
    del f["mask"]

with copy("no_obs_key.hdf5") as f:
    for name in f["data"]:
        del f["data"][name]["obs/object"]

with copy("nan_actions.hdf5") as f:
    a = f["data/demo_0/actions"][:]
    a[3, 2] = np.nan
    f["data/demo_0/actions"][...] = a

with copy("inf_actions.hdf5") as f:
    a = f["data/demo_0/actions"][:]
    a[1, 0] = np.inf
    f["data/demo_0/actions"][...] = a

with copy("string_actions.hdf5") as f:
    n = f["data/demo_0/actions"].shape[0]
    replace(f["data/demo_0"], "actions", np.array([b"up"] * n, dtype="S8"))

with copy("short_actions.hdf5") as f:
    a = f["data/demo_0/actions"][:]
    replace(f["data/demo_0"], "actions", a[:-1])

with copy("action_size.hdf5") as f:
    for name in f["data"]:
        a = f["data"][name]["actions"][:]
        replace(f["data"][name], "actions", a[:, :6])

with copy("nan_obs.hdf5") as f:
    o = f["data/demo_0/obs/object"][:]
    o[2, 0] = np.nan
    f["data/demo_0/obs/object"][...] = o

with copy("nan_next_obs.hdf5") as f:
    o = f["data/demo_0/next_obs/object"][:]
    o[2, 1] = np.nan
    f["data/demo_0/next_obs/object"][...] = o

with copy("obs_width.hdf5") as f:
    for group in ("obs", "next_obs"):
        o = f["data/demo_1"][group]["object"][:]
        replace(f["data/demo_1"][group], "object", o[:, :9])

with copy("empty_demo.hdf5") as f:
    d = f["data/demo_0"]
    for key in ("actions", "states", "rewards", "dones"):
        replace(d, key, d[key][:0])
    for group in ("obs", "next_obs"):
        for key in list(d[group].keys()):
            replace(d[group], key, d[group][key][:0])
    d.attrs["num_samples"] = 0

with copy("mask_missing_demo.hdf5") as f:
    f["mask/bad"] = np.array(["demo_0", "demo_99"], dtype="S")

with copy("mask_not_strings.hdf5") as f:
    f["mask/bad"] = np.array([0.5, 1.5])
