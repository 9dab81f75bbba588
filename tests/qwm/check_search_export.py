"""Python side of a QWM run's export (tests/qwm/test_export.cpp, SearchExport): torch.jit.load runs the
archive's world_model and critic, which must reproduce the native C++ outputs stored in the fixture,
and the depth-1 look-ahead of docs/training.md ("Deploying QWM: the world model and the critic") runs
over them. With the qwm module on PYTHONPATH (docs/python.md), qwm.TreeSearch runs over them too."""
import sys

import torch

m = torch.jit.load(sys.argv[1])
fixture = torch.jit.load(sys.argv[2])
if list(m.search_methods) != ["world_model", "critic"]:
    sys.exit(f"search_methods = {list(m.search_methods)}")
for name, got, expected in [("world_model", m.world_model(fixture.obs, fixture.actions), fixture.next_obs),
                            ("critic", m.critic(fixture.obs, fixture.actions), fixture.q)]:
    error = (got - expected).abs().max().item() if got.shape == expected.shape else float("inf")
    if error > 1e-5:
        sys.exit(f"{m.kind}.{name}: max |python - native| = {error:.3g} > 1e-5")

# The docs' example, as written there.
obs = fixture.obs[:1]                                        # [1, S]
n, lam = 8, 0.5
a = torch.cat([m(obs) for _ in range(n)], 0)                 # [n, A]: n draws of the policy
s = obs.expand(n, -1)                                        # [n, S]
s_next = m.world_model(s, a)                                 # [n, S]
score = m.critic(s, a) + lam * m.critic(s_next, m(s_next))   # [n]
action = a[score.argmax()]                                   # [A]
if action.shape != (m.action_dim,) or not torch.isfinite(score).all():
    sys.exit(f"look-ahead: action shape {tuple(action.shape)}, scores {score}")

try:
    import qwm
except ImportError:
    qwm = None
if qwm is not None:
    search = qwm.TreeSearch(
        sampler=lambda states, n: torch.stack([m(states) for _ in range(n)], 1),
        world_model=lambda states, actions, k: m.world_model(states, actions).unsqueeze(1).expand(-1, k, -1),
        critic=m.critic, deterministic=True, n=4, k=1, depth=2, n_leaf=4)
    out = search.search(fixture.obs)
    if out["action"].shape != fixture.actions.shape:
        sys.exit(f"TreeSearch: action shape {tuple(out['action'].shape)}")
print(f"{m.kind}: world_model and critic match native in python; look-ahead ran"
      f"{'; TreeSearch ran' if qwm is not None else ''}")
