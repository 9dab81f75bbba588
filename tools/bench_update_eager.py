#!/usr/bin/env python3
"""The critic-ensemble TD update of `qwm bench update`, written in eager PyTorch (Debian's python3-torch).

The same math as the stacked C++ update (tools/bench_update.cpp): a' from a tanh-Gaussian actor
sample at s', target r + 0.99 (1 - done) min of a random pair of target critics, MSE over all E
online critics (stacked weights, one baddbmm per layer, LayerNorm, ReLU), backward, Adam (3e-4),
Polyak (tau 0.005). It is written the way a PyTorch user would write it, with nothing compiled.

`qwm bench update --compare-eager` runs it as installed and with glibc's allocator tuned
(MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824) and prints both rates beside its own, and
tuned again with --bf16: the target and the online forward under torch.autocast("cpu",
dtype=torch.bfloat16), which is what a PyTorch user does for mixed precision on a CPU (the backward
follows the autocast forward's dtypes; weights, Adam and Polyak stay float32).

    python3 tools/bench_update_eager.py --ensemble 5 --hidden 128 --layers 2 --actor-hidden 128 --json
"""
import argparse
import contextlib
import json
import math
import os
import time

import torch


class StackedCritic(torch.nn.Module):
    """E MLPs as stacked weights [E, in, out]; LayerNorm (per-member gain and shift) and ReLU after each hidden layer."""

    def __init__(self, members, inputs, hidden, layers):
        super().__init__()
        sizes = [inputs] + [hidden] * layers + [1]
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        self.gains = torch.nn.ParameterList()
        self.shifts = torch.nn.ParameterList()
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = 1.0 / math.sqrt(n_in)
            self.weights.append(torch.nn.Parameter(torch.empty(members, n_in, n_out).uniform_(-bound, bound)))
            self.biases.append(torch.nn.Parameter(torch.empty(members, 1, n_out).uniform_(-bound, bound)))
            if i < layers:
                self.gains.append(torch.nn.Parameter(torch.ones(members, 1, n_out)))
                self.shifts.append(torch.nn.Parameter(torch.zeros(members, 1, n_out)))

    def forward(self, x, members=None):  # x [B, in] -> [E or len(members), B]
        def pick(t):
            return t if members is None else t.index_select(0, members)

        count = self.weights[0].shape[0] if members is None else members.numel()
        h = x.unsqueeze(0).expand(count, -1, -1)
        for i in range(len(self.gains)):
            h = torch.baddbmm(pick(self.biases[i]), h, pick(self.weights[i]))
            # h.float(): under autocast, torch 1.13 would run LayerNorm on bf16 with a slow kernel (about 4x the
            # whole forward at the cpu size); float32 statistics are also what the C++ path keeps. No-op in float32.
            h = torch.relu(torch.addcmul(pick(self.shifts[i]), torch.layer_norm(h.float(), (h.shape[-1],)),
                                         pick(self.gains[i])))
        return torch.baddbmm(pick(self.biases[-1]), h, pick(self.weights[-1])).squeeze(-1)


class GaussianActor(torch.nn.Module):
    def __init__(self, state_dim, action_dim, hidden):
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Linear(state_dim, hidden), torch.nn.ReLU(),
            torch.nn.Linear(hidden, hidden), torch.nn.ReLU(),
            torch.nn.Linear(hidden, 2 * action_dim))

    def sample(self, s, generator):
        mean, log_std = self.net(s).chunk(2, -1)
        log_std = log_std.clamp(-20.0, 2.0)
        u = mean + log_std.exp() * torch.randn(mean.shape, generator=generator)
        return torch.tanh(u)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ensemble", type=int, default=10)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--layers", type=int, default=3)
    parser.add_argument("--actor-hidden", type=int, default=256)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--state-dim", type=int, default=19)
    parser.add_argument("--action-dim", type=int, default=7)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--bf16", action="store_true",
                        help='the forwards under torch.autocast("cpu", dtype=torch.bfloat16) (mixed precision)')
    parser.add_argument("--phases", action="store_true",
                        help="also time the phases of the update one by one: target, forward, backward, Adam, Polyak")
    o = parser.parse_args()
    if min(o.ensemble - 1, o.hidden, o.layers, o.actor_hidden, o.batch, o.state_dim, o.action_dim, o.iters, o.rounds,
           o.threads) < 1:
        parser.error("every size and count must be >= 1 (and --ensemble >= 2)")
    torch.set_num_threads(o.threads)
    torch.manual_seed(o.seed)
    generator = torch.Generator().manual_seed(o.seed + 1)

    actor = GaussianActor(o.state_dim, o.action_dim, o.actor_hidden)
    critic = StackedCritic(o.ensemble, o.state_dim + o.action_dim, o.hidden, o.layers)
    target = StackedCritic(o.ensemble, o.state_dim + o.action_dim, o.hidden, o.layers)
    target.load_state_dict(critic.state_dict())
    for p in list(target.parameters()) + list(actor.parameters()):
        p.requires_grad_(False)
    optimizer = torch.optim.Adam(critic.parameters(), lr=3e-4)
    batches = [(torch.randn(o.batch, o.state_dim), torch.rand(o.batch, o.action_dim) * 2 - 1, torch.rand(o.batch),
                torch.randn(o.batch, o.state_dim), (torch.rand(o.batch) < 0.05).float()) for _ in range(8)]

    def autocast():
        return torch.autocast("cpu", dtype=torch.bfloat16) if o.bf16 else contextlib.nullcontext()

    def update(i, clock=None):  # clock: a list that gets the time after each phase
        def tick():
            if clock is not None:
                clock.append(time.perf_counter())

        s, a, r, s_next, done = batches[i % len(batches)]
        tick()
        with torch.no_grad(), autocast():
            a_next = actor.sample(s_next, generator)
            pair = torch.randperm(o.ensemble, generator=generator)[:2]
            q_next = target(torch.cat([s_next, a_next], -1), pair).min(0).values.float()
            y = r + 0.99 * (1 - done) * q_next
        tick()
        with autocast():
            q = critic(torch.cat([s, a], -1))
        loss = (q.float() - y.unsqueeze(0)).square().mean()
        tick()
        optimizer.zero_grad()
        loss.backward()
        tick()
        optimizer.step()
        tick()
        with torch.no_grad():
            for t, p in zip(target.parameters(), critic.parameters()):
                t.lerp_(p, 0.005)
        tick()

    for i in range(3):  # warm-up, as the C++ bench
        update(i)
    times = []
    for i in range(o.iters * o.rounds):
        start = time.perf_counter()
        update(i)
        times.append(time.perf_counter() - start)
    times.sort()
    n = len(times)
    median = times[n // 2] if n % 2 else 0.5 * (times[n // 2 - 1] + times[n // 2])
    phases = {}
    if o.phases:
        names = ["target_ms", "forward_ms", "backward_ms", "adam_ms", "polyak_ms"]
        rows = []
        for i in range(o.iters * o.rounds):
            clock = []
            update(i, clock)
            rows.append([1000 * (b - a) for a, b in zip(clock[:-1], clock[1:])])
        for j, name in enumerate(names):
            column = sorted(row[j] for row in rows)
            phases[name] = column[len(column) // 2]
    report = {"benchmark": "update-eager", "updates_per_s": 1.0 / median, "best_updates_per_s": 1.0 / times[0],
              "torch": torch.__version__, "threads": torch.get_num_threads(), "ensemble": o.ensemble,
              "hidden": [o.hidden] * o.layers, "actor_hidden": o.actor_hidden, "batch": o.batch,
              "allocator_tuned": os.environ.get("MALLOC_MMAP_MAX_") == "0",
              "dtype": "autocast-bfloat16" if o.bf16 else "float32", **phases}
    if o.json:
        print(json.dumps(report))
    else:
        print(f"eager PyTorch {torch.__version__}: {report['updates_per_s']:.1f} updates/s "
              f"(best {report['best_updates_per_s']:.1f}), E={o.ensemble} hidden={o.layers}x{o.hidden} batch={o.batch}, "
              f"{report['threads']} thread(s), allocator tuned: {report['allocator_tuned']}, {report['dtype']}")
        if phases:
            print("  median phases: " + ", ".join(f"{k[:-3]} {v:.3f} ms" for k, v in phases.items()))


if __name__ == "__main__":
    main()
