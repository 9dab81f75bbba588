"""QWM from Python: the project's envs, trained runs (with the search) and datasets.

Built by CMake into <build>/python/qwm; see docs/python.md for every call and its errors.
"""
import torch  # first: the module's tensors are this torch's (the same LibTorch build)

from ._qwm import (  # noqa: F401  (the public names)
    Dataset,
    Env,
    Run,
    TreeSearch,
    env_names,
    load_run,
    load_transitions,
    make_env,
    open_dataset,
)

__all__ = ["Dataset", "Env", "Run", "TreeSearch", "env_names", "load_run", "load_transitions", "make_env", "open_dataset"]
