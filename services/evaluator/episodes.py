"""One closed-loop episode: a trained policy drives the simulated robot until the episode ends.

The policy acts through :class:`doorpass.runtime.PolicyAdapter` (T_a actions of each chunk, then a
new chunk); the episode ends as the environment ends it: success (the base is through the
doorway), a breaking collision, an unstable simulation, or the time limit. How far a failure got
is the world's own progress record (lever turned, door unlatched, largest door angle, passed).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from doorpass.runtime import PolicyAdapter
from doorpass.seeding import scene_seed
from doorpass.sim.outcome import EpisodeEnd

if TYPE_CHECKING:
    from doorpass.sim.env import DoorPassEnv
    from doorpass.sim.video import EpisodeVideo


@dataclass
class EpisodeOutcome(EpisodeEnd):
    """What one evaluation episode did (JSON-ready through :meth:`to_json`)."""

    chunk_seconds: list[float] = field(default_factory=list)
    """Wall time of each control step that predicted a chunk, s."""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def run_policy_episode(
    env: DoorPassEnv,
    adapter: PolicyAdapter,
    evaluation_seed: int,
    index: int,
    video: EpisodeVideo | None = None,
) -> EpisodeOutcome:
    """Episode ``index`` of the evaluation seeded ``evaluation_seed``, driven by ``adapter``.

    The scene is ``scene_seed(evaluation_seed, index)`` (as a collection with that seed would draw
    it) and the policy's sampling noise is seeded by the same number, so a rerun repeats it.
    """
    seed = scene_seed(evaluation_seed, index)
    observation, info = env.reset(seed=seed)
    adapter.reset(seed)
    if video is not None:
        video.capture(env.world)
    while True:
        action = adapter.act(observation, info["privileged"])
        observation, _, terminated, truncated, info = env.step(action)
        if video is not None:
            video.capture(env.world)
        if terminated or truncated:
            break
    return EpisodeOutcome(
        **EpisodeEnd.fields_from_info(index, seed, info), chunk_seconds=list(adapter.chunk_seconds)
    )
