"""Detecting a diverged simulation: MuJoCo's warning counters and finite, bounded accelerations."""

from __future__ import annotations

# The rendering module chooses MuJoCo's GL backend, so it is imported before MuJoCo.
from doorpass.sim import rendering  # noqa: F401  isort: skip

import mujoco
import numpy as np

from doorpass.errors import DoorpassError

QACC_LIMIT = 1e7
"""Largest plausible generalized acceleration; beyond it the simulation is declared unstable."""

_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


class SimulationUnstable(DoorpassError):
    """The physics diverged (NaN or huge accelerations, or MuJoCo reported bad accelerations)."""


def check_stable(data: mujoco.MjData) -> None:
    """Raise :class:`SimulationUnstable` if the physics in ``data`` diverged since the last reset."""
    # MuJoCo resets the data silently after a bad state: its warning counters are the evidence.
    for warning in _INSTABILITY_WARNINGS:
        if data.warning[warning].number > 0:
            raise SimulationUnstable(f"simulation unstable at t={data.time:.3f} s (MuJoCo {warning.name})")
    finite = np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)) and np.all(np.isfinite(data.qacc))
    if not finite or np.max(np.abs(data.qacc)) > QACC_LIMIT:
        raise SimulationUnstable(f"simulation unstable at t={data.time:.3f} s (non-finite or huge accelerations)")
