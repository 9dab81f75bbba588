"""Python side of the export round trip (tests/qwm/test_export.cpp): torch.jit.load runs the policy
exported by QWM and must reproduce the native C++ actions stored in the fixture module. With a third
argument "pixel" the policy reads (agentview_rgb, eye_in_hand_rgb, proprio, tokens)."""
import sys

import torch

policy = torch.jit.load(sys.argv[1])
fixture = torch.jit.load(sys.argv[2])
pixel = len(sys.argv) > 3 and sys.argv[3] == "pixel"
inputs = [fixture.agentview_rgb, fixture.eye_in_hand_rgb, fixture.proprio, fixture.tokens] if pixel else [fixture.obs]
expected = fixture.expected
# Stochastic policies are compared given the noise the native act() drew (an empty noise: rlpd).
got = policy.act_from_noise(*inputs, fixture.noise) if fixture.noise.dim() > 1 else policy(*inputs)
if got.shape != expected.shape:
    sys.exit(f"shape {tuple(got.shape)} != native {tuple(expected.shape)}")
error = (got - expected).abs().max().item()
if error > 1e-5:
    sys.exit(f"{policy.kind}: max |python - native| = {error:.3g} > 1e-5")
actions = policy(*inputs)
if actions.shape != (inputs[0].shape[0], policy.action_dim) or actions.abs().max().item() > 1:
    sys.exit(f"policy(...) gave shape {tuple(actions.shape)} / max |a| {actions.abs().max().item()}")
print(f"{policy.kind}{' from pixels' if pixel else ''}: python matches native, max error {error:.2g}")
