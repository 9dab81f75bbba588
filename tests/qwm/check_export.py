"""Python side of the export round trip (tests/qwm/test_export.cpp): torch.jit.load runs the policy
exported by QWM and must reproduce the native C++ actions stored in the fixture module."""
import sys

import torch

policy = torch.jit.load(sys.argv[1])
fixture = torch.jit.load(sys.argv[2])
obs, expected = fixture.obs, fixture.expected
got = policy.act_from_noise(obs, fixture.noise) if policy.kind == "expo" else policy(obs)
if got.shape != expected.shape:
    sys.exit(f"shape {tuple(got.shape)} != native {tuple(expected.shape)}")
error = (got - expected).abs().max().item()
if error > 1e-5:
    sys.exit(f"{policy.kind}: max |python - native| = {error:.3g} > 1e-5")
actions = policy(obs)
if actions.shape != (obs.shape[0], policy.action_dim) or actions.abs().max().item() > 1:
    sys.exit(f"policy(obs) gave shape {tuple(actions.shape)} / max |a| {actions.abs().max().item()}")
print(f"{policy.kind}: python matches native, max error {error:.2g}")
