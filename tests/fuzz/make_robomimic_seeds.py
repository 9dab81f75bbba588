"""Writes the seed corpus of fuzz_robomimic: small Robomimic-layout HDF5 files (each < 50 kB) that
load_robomimic_demos(path, "" or "train", ["robot0_eef_pos", "object"]) reads, in the storage
variants h5py and Robomimic produce (contiguous / chunked + gzip + shuffle, float64 / float32,
fixed- and variable-length mask strings, old and new file format, LIBERO-style uint8 dones).

usage: /usr/bin/python3 make_robomimic_seeds.py CORPUS_DIR EXTRA_DIR

Strings are fixed-length in CORPUS_DIR. EXTRA_DIR (tests/fuzz/corpus_extra/fuzz_robomimic) gets
a seed with variable-length strings (env_args and the mask, as h5py writes a Python str, and as
Robomimic's files hold env_args): libhdf5 1.10.8 overflows its heap or hangs in its global heap
on some corruptions of those (tests/fuzz/crashes/fuzz_robomimic/), so the ctest run (label fuzz)
does not start from it. HDF5 records modification times: the files differ from run to run.
"""
import json
import os
import sys

import h5py
import numpy as np

corpus, extra_dir = sys.argv[1], sys.argv[2]
os.makedirs(corpus, exist_ok=True)
os.makedirs(extra_dir, exist_ok=True)


def write(name, lengths=(3, 2), dtype=np.float64, mask="fixed", libver="latest",
          dataset_kwargs=None, dones_dtype=np.int64, image=False, states=False, extra=None,
          out=corpus):
    path = os.path.join(out, name)
    kw = dataset_kwargs or {}
    with h5py.File(path, "w", libver=libver) as f:
        data = f.create_group("data")
        for i, n in enumerate(lengths):
            ep = data.create_group("demo_{}".format(i))
            t = np.arange(n, dtype=np.float64)[:, None]
            ep.create_dataset("actions", data=(np.tanh(t + np.arange(2)[None, :]) * 0.5).astype(dtype), **kw)
            if states:
                ep.create_dataset("states", data=(t + np.arange(4)[None, :] / 10).astype(dtype), **kw)
            rewards = np.zeros(n, dtype=dtype)
            dones = np.zeros(n, dtype=dones_dtype)
            if n:
                rewards[-1] = 1
                dones[-1] = 1
            ep.create_dataset("rewards", data=rewards)
            ep.create_dataset("dones", data=dones)
            for group, shift in (("obs", 0.0), ("next_obs", 1.0)):
                ep.create_dataset(group + "/robot0_eef_pos", data=(t + shift + np.zeros((1, 3))).astype(dtype), **kw)
                ep.create_dataset(group + "/object", data=(i + t + shift + np.arange(4)[None, :] / 100).astype(dtype), **kw)
            if image:
                img = np.zeros((n, 4, 4, 3), dtype=np.uint8)
                img[..., 0] = np.arange(n)[:, None, None]
                ep.create_dataset("obs/agentview_image", data=img, chunks=(1, 4, 4, 3) if n else None,
                                  compression="gzip" if n else None)
            ep.attrs["num_samples"] = n
        data.attrs["total"] = int(sum(lengths))
        env_args = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {}})
        data.attrs["env_args"] = env_args if mask == "vlen" else np.bytes_(env_args)
        names = ["demo_{}".format(i) for i in range(len(lengths))]
        train = names[:1] if len(names) > 1 else names
        if mask == "fixed":
            f["mask/train"] = np.array(train, dtype="S")
            f["mask/valid"] = np.array(names[1:], dtype="S")
        elif mask == "vlen":
            f.create_dataset("mask/train", data=train, dtype=h5py.string_dtype())
        if extra:
            extra(f)
    size = os.path.getsize(path)
    assert size < 50_000, (name, size)
    print(name, size)


write("contiguous_f64.hdf5", states=True)
write("earliest_format.hdf5", lengths=(2,), libver="earliest")
write("chunked_gzip.hdf5", lengths=(4, 1),
      dataset_kwargs={"chunks": True, "compression": "gzip", "shuffle": True})
write("float32_vlen_mask.hdf5", dtype=np.float32, mask="vlen", out=extra_dir)
write("uint8_dones.hdf5", lengths=(2,), dones_dtype=np.uint8)
write("no_mask.hdf5", lengths=(1,), mask="none")
write("image_obs.hdf5", lengths=(2,), image=True)
write("empty_demo.hdf5", lengths=(0, 2))
write("model_file_attr.hdf5", lengths=(2,),
      extra=lambda f: f["data/demo_0"].attrs.create("model_file", np.bytes_("<mujoco/>")))
