"""Pinned outputs: three optimizer steps and one prediction of small policies from fixed seeds.

A refactor that changes initialization order, the noise schedule, the sampler, normalization or the
loss changes these numbers. If a change is meant to alter results, re-pin the values here in the
same change and say why (the numbers were produced by this file's ``_train_and_predict``).

Re-pinned when the DDIM sampler was made to agree with diffusers' ``DDIMScheduler`` (float32
schedule, "leading" step spacing, noise estimate taken before clipping) and training crops became
one per camera per window (the visual losses), and again when ACT's attention got its own
``Linear`` projections (so LoRA reaches them; new initialization, ACT's values), and again when
``privileged`` gained the six hand-to-handle columns (the ``state`` policies' input grew: their values).
"""

from __future__ import annotations

import pytest
import torch

from doorpass.policy import make_policy
from policy_inputs import random_batch, random_stats, tiny

torch.set_num_threads(1)

PINNED = {
    "diffusion": (
        [0.40088, 0.35963, 0.31551],
        [[0.7421, 0.06, -0.1004, -0.2746, -0.1261], [0.4865, 0.073, -0.1325, -0.3991, 0.3463]],
        -0.04807,
    ),
    "state": (
        [0.40324, 0.38813, 0.34359],
        [[-0.2066, 0.0455, -0.1795, 0.1406, -0.0854], [0.5743, 0.0495, 0.3634, -0.2634, -0.1603]],
        0.05898,
    ),
    "state-epsilon": (
        [1.14973, 1.1721, 1.13542],
        [[-0.5542, -0.9615, -0.8862, 0.8615, 0.1348], [0.7999, -1.0158, -0.2326, -0.3976, 0.3991]],
        -0.0368,
    ),
    "act": (
        [74.30518, 55.86925, 41.32285],
        [[0.2046, -0.0751, 0.0707, 0.4147, 0.0241], [0.1449, -0.099, 0.0288, 0.2933, 0.0572]],
        0.09053,
    ),
}


def _train_and_predict(kind: str) -> tuple[list[float], torch.Tensor]:
    torch.manual_seed(0)
    config = tiny(kind)
    policy = make_policy(config, random_stats(config))
    batch = random_batch(config, batch_size=2, seed=5)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    losses = []
    for step in range(3):
        optimizer.zero_grad()
        torch.manual_seed(10 + step)
        loss = policy.compute_loss(batch)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    policy.eval()
    return losses, policy.predict_chunk(batch, generator=torch.Generator().manual_seed(2))


@pytest.mark.parametrize("kind", sorted(PINNED))
def test_outputs_match_the_pinned_values(kind):
    losses, chunk = _train_and_predict(kind)
    pinned_losses, pinned_rows, pinned_mean = PINNED[kind]
    assert losses == pytest.approx(pinned_losses, rel=1e-3)
    assert torch.allclose(chunk[0, 2:4, :5], torch.tensor(pinned_rows), atol=2e-3)
    assert chunk.mean().item() == pytest.approx(pinned_mean, abs=2e-4)
