"""The Python module against the qwm program (docs/python.md): a Python rollout equals the C++ one,
act() with the search on and off equals `qwm eval`, and every bad input raises a Python exception
with a one-line message. Usage: test_qwm.py <path to qwm> (PYTHONPATH holds <build>/python)."""
import json
import os
import shutil

import h5py
import numpy as np
import subprocess
import sys
import tempfile

import torch

import qwm

QWM = sys.argv[1]
ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
failures = []


def check(condition, what):
    if not condition:
        failures.append(what)
        print("FAIL:", what)


def run_qwm(*args):
    out = subprocess.run([QWM, "--threads", "1", *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"qwm {' '.join(args)} failed: {out.stderr}")
    return out.stdout


def check_env_calls():
    env = qwm.make_env("can", horizon=20)
    check("can" in qwm.env_names() and env.action_dim == 7 and env.horizon == 20, "can's names and sizes")
    obs = env.reset(5)
    spec = env.observation_spec
    check(list(obs) == list(spec), f"obs keys {list(obs)} != spec {list(spec)}")
    check(all(tuple(obs[k].shape) == spec[k] and obs[k].dtype == torch.float64 for k in obs), "obs shapes / dtypes")
    check("robot0_eef_pos" in obs and "object" in obs, "robosuite's key names")
    image = env.render("agentview", 32, 24)
    check(image.dtype == torch.uint8 and tuple(image.shape) == (24, 32, 3), f"render: {image.dtype} {tuple(image.shape)}")
    state = env.get_state()
    out = env.step(torch.zeros(7))
    check(len(out) == 5 and isinstance(out[4], dict) and "success" in out[4], "step's Gymnasium tuple")
    env.set_state(state)
    again = env.observe()
    check(all(torch.equal(again[k], obs[k]) for k in obs), "set_state(get_state()) restores the observation")
    first = [env.reset(9)["object"]] + [env.step([0.1] * 7)[0]["object"] for _ in range(3)]
    second = [env.reset(9)["object"]] + [env.step(torch.full((7,), 0.1, dtype=torch.float64))[0]["object"] for _ in range(3)]
    check(all(torch.equal(a, b) for a, b in zip(first, second)), "a seed replays the same episode")
    pixel = qwm.make_env("libero_2", image_width=16, image_height=16)
    pobs = pixel.reset(0)
    check(tuple(pobs["agentview_rgb"].shape) == (16, 16, 3) and pixel.instruction != "", "a pixel task's cameras")


def replays_collect(path, task, seed, horizon, obs_key, **env_options):
    """Whether qwm collect's episode (C++), replayed through qwm.Env from its seed, gives the
    file's states, `obs_key` observations and rewards bit for bit."""
    demo = qwm.open_dataset(path).read_demo("demo_0")
    env = qwm.make_env(task, horizon=horizon, **env_options)
    obs = env.reset(seed)
    same = True
    for t in range(demo["actions"].shape[0]):
        same &= torch.equal(env.get_state(), demo["states"][t]) and torch.equal(obs[obs_key], demo["obs"][obs_key][t])
        obs, reward, terminated, truncated, info = env.step(demo["actions"][t])
        same &= reward == demo["rewards"][t].item()
    return same and demo["actions"].shape[0] > 0


def check_rollout_equals_collect(work):
    path = os.path.join(work, "can.hdf5")
    run_qwm("collect", "--task", "can", "--episodes", "1", "--seed", "3", "--all", "--horizon", "40", "--out", path)
    data = qwm.open_dataset(path)
    check(data.demo_names == ["demo_0"] and data.layout == "robomimic", f"dataset: {data.demo_names} {data.layout}")
    check(replays_collect(path, "can", 3, 40, "object"), "the Python rollout of can equals qwm collect's")
    check("train" in data.filter_keys and set(data.filter("train")) <= set(data.demo_names), "filter keys (masks)")
    check("env_name" in json.loads(data.env_args), "env_args")
    pixels = os.path.join(work, "libero.hdf5")
    run_qwm("collect", "--task", "libero_2", "--episodes", "1", "--seed", "1", "--all", "--horizon", "20", "--size", "16",
            "--out", pixels)
    libero = qwm.open_dataset(pixels)
    check(libero.layout == "libero" and libero.instruction == qwm.make_env("libero_2").instruction, "a LIBERO file")
    check(tuple(libero.read_demo("demo_0")["robot_states"].shape)[1:] == (9,), "LiberoReader's robot_states")
    check(replays_collect(pixels, "libero_2", 1, 20, "agentview_rgb", image_width=16, image_height=16),
          "the Python rollout of libero_2 (images) equals qwm collect's")
    keys = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"]
    transitions = qwm.load_transitions(path, keys)
    demo = data.read_demo("demo_0")
    n = demo["actions"].shape[0]
    check(tuple(transitions["obs"].shape) == (n, 23), f"load_transitions obs {tuple(transitions['obs'].shape)}")
    check(torch.equal(transitions["actions"], demo["actions"].float()), "load_transitions actions")
    check(transitions["demo_names"] == ["demo_0"] and transitions["episode_lengths"].tolist() == [n], "load_transitions episodes")
    return path


def python_eval(run, env, episodes, seed, search):
    """`qwm eval --parallel 1`'s loop: the generator seeded once, episode i reset with seed + i."""
    run.reset(seed)
    outcomes, steps = [], 0
    for i in range(episodes):
        obs, done, success = env.reset(seed + i), False, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(run.act(obs, search=search, episode=i))
            success = info["success"]
            done = terminated or truncated or success
            steps += 1
        outcomes.append(int(success))
    return outcomes, steps / episodes


def write_reach_demos(path, episodes=8):
    """reach1d expert episodes (move toward the goal) in Robomimic's layout, written with h5py."""
    env = qwm.make_env("reach1d", horizon=30)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for i in range(episodes):
            obs, done, rows = env.reset(100 + i)["state"], False, {k: [] for k in ("obs", "next_obs", "actions", "rewards", "dones")}
            while not done:
                action = torch.clamp((obs[1] - obs[0]) * 5, -1, 1).reshape(1)
                after, reward, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                for key, value in zip(rows, (obs, after["state"], action, reward, int(done))):
                    rows[key].append(np.asarray(value))
                obs = after["state"]
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = len(rows["actions"])
            for key in ("obs", "next_obs"):
                demo.create_dataset(f"{key}/state", data=np.stack(rows[key]))
            demo.create_dataset("actions", data=np.stack(rows["actions"]))
            demo.create_dataset("rewards", data=np.array(rows["rewards"], dtype=np.float64))
            demo.create_dataset("dones", data=np.array(rows["dones"], dtype=np.int64))
            total += len(rows["actions"])
        data.attrs["total"] = total


def check_run(work):
    """A reach1d run and a world model trained here; act() in a Python loop against qwm eval."""
    run_qwm("train", "--config", os.path.join(ROOT, "configs/reach1d/rlpd.yaml"), f"runs_dir={work}/runs", "name=toy",
            "train.env_steps=400", "train.start_steps=100", "train.eval_episodes=2", "train.progress=false")
    demos = os.path.join(work, "reach.hdf5")
    write_reach_demos(demos)
    run_qwm("train-wm", "--data", demos, "--out", os.path.join(work, "wm"), "--steps", "30", "replay.obs_keys=[state]")
    folder = os.path.join(work, "runs", "toy")
    learned = [f"world_model.path={work}/wm/world_model.pt"]
    run = qwm.load_run(folder, overrides=learned)
    check(run.config["task"] == "reach1d" and run.state_dim == 2 and run.action_dim == 1, "the run's config dict / sizes")
    env = run.make_env()
    for search in ("off", "on"):
        expected = json.loads(run_qwm("eval", "--run", folder, "--episodes", "4", "--parallel", "1", "--seed", "11",
                                      "--search", search, "--json", *learned))
        outcomes, length = python_eval(run, env, 4, 11, search == "on")
        check(outcomes == expected["episode_success"] and abs(length - expected["mean_length"]) < 1e-9,
              f"search {search}: Python {outcomes} / {length} != qwm eval {expected['episode_success']} / {expected['mean_length']}")
    batch = run.act(torch.zeros(3, 2), search=True)
    check(tuple(batch.shape) == (3, 1), f"a batch of states acts row by row: {tuple(batch.shape)}")
    return folder, learned


SEARCH_KEYS = ["n", "k", "depth", "beam", "n_leaf", "lambda", "agg_node", "agg_leaf", "agg_branch", "combine", "alpha",
               "select", "collapse_deterministic", "anchor", "margin"]


def identity(states, actions, k):
    return states.unsqueeze(1).expand(-1, k, -1)


def check_search(folder, learned):
    """qwm.TreeSearch over Python callables (the run's sampler, world model and critic) chooses what
    the C++ search inside run.act(search=True) chooses; with an identity world model too."""
    states = torch.rand(5, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    for overrides, world_model in ((learned, None), (["world_model.kind=identity"], identity)):
        run = qwm.load_run(folder, overrides=overrides)
        params = {key: run.config["search"][key] for key in SEARCH_KEYS}
        search = qwm.TreeSearch(run.sample, world_model or run.world_model, run.critic,
                                deterministic=world_model is identity, **params)
        check(search.depth == params["depth"] and search.depth > 0, f"TreeSearch params: depth {search.depth}")
        run.reset(3)
        expected = run.act(states, search=True)
        run.reset(3)
        result = search.search(states)
        check(torch.equal(result["action"], expected),
              f"{overrides}: Python TreeSearch {result['action'].flatten()} != C++ {expected.flatten()}")
        check(tuple(result["scores"].shape) == (5, params["n"]), f"scores {tuple(result['scores'].shape)}")
    actions = run.sample(states, 1)[:, 0]
    check(torch.equal(run.world_model(states, actions, k=3), identity(states, actions, 3)), "run.world_model (identity)")


def expect_error(kind, fragment, call):
    try:
        call()
    except kind as e:
        message = str(e)
        check(fragment in message and "\n" not in message, f"{kind.__name__} {message!r} lacks {fragment!r} or is not one line")
        return
    except Exception as e:  # noqa: BLE001
        check(False, f"{type(e).__name__} {e!r} instead of {kind.__name__} with {fragment!r}")
        return
    check(False, f"no {kind.__name__} with {fragment!r}")


def check_bad_inputs(work, dataset, folder):
    env = qwm.make_env("can", horizon=20)
    expect_error(ValueError, "lift", lambda: qwm.make_env("no_such_task"))
    expect_error(RuntimeError, "reset", lambda: env.step(torch.zeros(7)))
    env.reset(0)
    expect_error(ValueError, "7-D action", lambda: env.step(torch.zeros(3)))
    expect_error(ValueError, "dimension", lambda: env.step(torch.zeros(2, 7)))
    expect_error(ValueError, "floating-point", lambda: env.step(torch.zeros(7, dtype=torch.int64)))
    expect_error(ValueError, "NaN", lambda: env.step(torch.full((7,), float("nan"))))
    expect_error(ValueError, "NaN", lambda: env.step([0, 0, 0, float("inf"), 0, 0, 0]))
    expect_error(ValueError, "expected a tensor", lambda: env.step("forward"))
    expect_error(ValueError, "dense", lambda: env.step(torch.zeros(7).to_sparse()))
    expect_error(ValueError, "state", lambda: env.set_state(torch.zeros(3, dtype=torch.float64)))
    expect_error(ValueError, "no_such_camera", lambda: env.render("no_such_camera", 16, 16))
    missing = os.path.join(work, "no_such_run")
    expect_error(RuntimeError, "no_such_run", lambda: qwm.load_run(missing))
    expect_error(RuntimeError, "no.such", lambda: qwm.load_run(folder, overrides=["no.such=1"]))
    pixel_run = os.path.join(work, "pixel_run")  # the run folder, its config naming a pixel task
    shutil.copytree(folder, pixel_run)
    with open(os.path.join(folder, "config.yaml")) as f, open(os.path.join(pixel_run, "config.yaml"), "w") as out:
        out.write(f.read().replace("task: reach1d", "task: libero_28"))
    expect_error(ValueError, "is a pixel run", lambda: qwm.load_run(pixel_run))
    damaged = os.path.join(work, "damaged_run")  # the run folder, its checkpoint cut to a third
    shutil.copytree(folder, damaged)
    checkpoint = os.path.join(damaged, "checkpoints", "latest.pt")
    with open(checkpoint, "rb") as f:
        data = f.read()
    with open(checkpoint, "wb") as f:
        f.write(data[: len(data) // 3])
    expect_error(RuntimeError, "corrupt", lambda: qwm.load_run(damaged))
    run = qwm.load_run(folder)
    run_identity = qwm.load_run(folder, overrides=["world_model.kind=identity"])
    expect_error(ValueError, "takes 2 values", lambda: run.act(torch.zeros(5)))
    expect_error(ValueError, "NaN", lambda: run.act(torch.tensor([float("nan"), 0.0])))
    expect_error(ValueError, "dimension", lambda: run.act(torch.zeros(1, 1, 2)))
    expect_error(RuntimeError, "world_model", lambda: run.act(torch.zeros(2), search=True))
    expect_error(RuntimeError, "no_such_file", lambda: qwm.open_dataset(os.path.join(work, "no_such_file.hdf5")))
    garbage = os.path.join(work, "garbage.hdf5")
    with open(garbage, "wb") as f:
        f.write(b"not an hdf5 file" * 64)
    expect_error(RuntimeError, "garbage", lambda: qwm.open_dataset(garbage))
    expect_error(ValueError, "no_such_key", lambda: qwm.load_transitions(dataset, ["no_such_key"]))
    expect_error(ValueError, "demo_99", lambda: qwm.open_dataset(dataset).read_demo("demo_99"))
    expect_error(RuntimeError, "no_such_key", lambda: qwm.TreeSearch(run.sample, identity, run.critic, no_such_key=1))
    expect_error(RuntimeError, "depth", lambda: qwm.TreeSearch(run.sample, identity, run.critic, depth=-1))
    flat = qwm.TreeSearch(run.sample, lambda s, a, k: s, run.critic, depth=1)
    expect_error(ValueError, "world_model: expected 3 dimension", lambda: flat.search(torch.zeros(2, 2)))
    wide = qwm.TreeSearch(run.sample, lambda s, a, k: torch.zeros(s.shape[0], k, 3), run.critic, depth=1)
    expect_error(ValueError, "world_model returned shape", lambda: wide.search(torch.zeros(2, 2)))
    nan_critic = qwm.TreeSearch(run.sample, identity, lambda s, a: torch.full((s.shape[0],), float("nan")), depth=1)
    check(bool(nan_critic.search(torch.zeros(2, 2))["all_nan"].all()), "a NaN critic gives all_nan, as the C++ search does")
    expect_error(ValueError, "k must be >= 1", lambda: run_identity.world_model(torch.zeros(2, 2), torch.zeros(2, 1), 0))
    failing = qwm.TreeSearch(run.sample, identity, lambda s, a: 1 / 0, depth=1)
    expect_error(ZeroDivisionError, "division", lambda: failing.search(torch.zeros(2, 2)))
    expect_error(ValueError, "actions", lambda: run.critic(torch.zeros(2, 2), torch.zeros(3, 1)))
    expect_error(ValueError, "no world model", lambda: run.world_model(torch.zeros(2, 2), torch.zeros(2, 1)))



def check_other_torch_refused():
    """Another torch in the process is refused at import, in one line, before the module loads."""
    code = "import torch; torch.__version__ = '9.9.0'; import qwm"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    last = out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ""
    check(out.returncode == 1 and last.startswith("ImportError: qwm was built with LibTorch"), f"another torch: {last!r}")


def main():
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as work:
        check_other_torch_refused()
        check_env_calls()
        dataset = check_rollout_equals_collect(work)
        folder, learned = check_run(work)
        check_search(folder, learned)
        check_bad_inputs(work, dataset, folder)
    if failures:
        raise SystemExit(f"{len(failures)} check(s) failed")
    print("python module ok")


if __name__ == "__main__":
    main()
