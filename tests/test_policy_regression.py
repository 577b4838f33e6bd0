"""Pinned outputs: three optimizer steps and one prediction of small policies from fixed seeds.

A refactor that changes initialization order, the noise schedule, the sampler, normalization or the
loss changes these numbers. If a change is meant to alter results, re-pin the values here in the
same change and say why (the numbers were produced by this file's ``_train_and_predict``).
"""

from __future__ import annotations

import pytest
import torch

from doorpass.policy import make_policy
from policy_inputs import random_batch, random_stats, tiny

torch.set_num_threads(1)

PINNED = {
    "diffusion": (
        [0.37666, 0.38378, 0.32627],
        [[0.6426, -0.0153, 0.0386, -0.2803, 0.0989], [0.2105, 0.3227, 0.2832, -0.6908, 0.4398]],
        -0.03369,
    ),
    "state": (
        [0.37877, 0.35457, 0.32644],
        [[0.4688, -0.0273, -0.095, 0.2988, -0.206], [0.1159, -0.2591, -0.271, 0.8429, -0.0521]],
        -0.07019,
    ),
    "state-epsilon": (
        [1.14416, 1.17924, 1.07014],
        [[-0.8692, -1.2945, -1.1466, -0.6082, -1.2561], [1.4373, -0.7474, 1.1148, -0.9262, 0.7148]],
        0.04528,
    ),
    "act": (
        [74.12081, 57.30111, 41.72455],
        [[0.3293, 0.3, -0.0921, 0.0585, 0.0809], [0.2174, 0.3743, 0.4894, -0.0445, -0.0185]],
        0.02505,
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
