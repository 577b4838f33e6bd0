"""Seeds: every randomized thing in an episode is drawn from one integer scene seed."""

from __future__ import annotations

import numpy as np


def scene_seed(collection_seed: int, index: int) -> int:
    """The scene seed of episode ``index`` of a collection started with ``collection_seed``.

    Depends on the two numbers alone, so the same collection gives the same scenes whatever the
    number of workers or machines, and different collections do not share scenes.
    """
    if collection_seed < 0 or index < 0:
        raise ValueError(f"seeds and indices are non-negative, got {collection_seed}, {index}")
    state = np.random.SeedSequence([collection_seed, index]).generate_state(1, dtype=np.uint32)
    return int(state[0])


TUNING_SEEDS: tuple[int, ...] = (0, 1, 3, 5, 7, 11, 2024, 4048, 314159)
"""Seeds the project's own tuning used, in one place: the expert was tuned on collections with
these seeds, and policy recipes and checkpoints were compared and chosen by evaluations with these
seeds (314159: the learning curves that picked each run's checkpoint). Figures the project
reports come from other seeds (``docs/evaluation.md`` says which); a test that needs an episode
nobody tuned on picks a seed outside this tuple."""


EVALUATION_SEED_DEFAULT = 1_000_000
"""Default evaluation seed of closed-loop runs of a model (``doorpass eval``, ``promote``, the
simulated robot): far from the collection seeds people pick (0, 1, 2, ...)."""
