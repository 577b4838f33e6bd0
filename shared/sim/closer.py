"""An overhead door closer of an EN 1154 power size: its moments, its hydraulics, drawing one.

A rack-and-pinion closer stores the opening in a spring and gives it back through a hydraulic
valve. Seen from the hinge it is

- a spring moment toward shut that falls linearly as the door opens;
- internal friction (rack, pinion, seals): closing, the door gets the spring moment less the
  friction, opening, the user pays the spring moment plus the friction. Their ratio near shut is
  the closer's efficiency;
- hydraulic damping while closing, set by two valves: the sweep valve above ``latch_zone`` and the
  latch valve below it; while opening the check valve lets the oil pass (a small damping), except
  past the back-check angle, where a back-check valve damps the opening.

EN 1154 rates a closer by power size 1-7 (:data:`EN1154_POWER_SIZES`): a minimum closing moment
near shut and at 90 degrees, a maximum opening moment up to 60 degrees and a minimum efficiency.
:func:`draw_closer` draws a closer inside those limits for a size; the door mechanism applies it.
Angles are hinge angles in rad (0 = shut, positive open), moments in N·m, velocities in rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from doorpass.sim.config import CloserConfig

SHUT_BAND = math.radians(4.0)
"""EN 1154 rates the closing moment near shut between 0 and 4 degrees, rad."""
OPEN_BAND = (math.radians(88.0), math.radians(92.0))
"""... and at 90 degrees between 88 and 92 degrees, rad."""


@dataclass(frozen=True)
class PowerSize:
    """One EN 1154 power size (docs/simulation.md gives the table and its source)."""

    size: int
    max_leaf_width: float
    """Largest recommended leaf width, m."""
    test_door_mass: float
    """Mass of the standard's test door, kg."""
    closing_moment_shut: float
    """Least closing moment between 0 and 4 degrees, N·m."""
    closing_moment_90: float
    """Least closing moment between 88 and 92 degrees, N·m."""
    opening_moment_max: float
    """Largest opening moment between 0 and 60 degrees, N·m."""
    efficiency: float
    """Least closing-to-opening moment ratio between 0 and 4 degrees."""


EN1154_POWER_SIZES: dict[int, PowerSize] = {
    p.size: p
    for p in (
        PowerSize(1, 0.75, 20.0, 9.0, 3.0, 26.0, 0.50),
        PowerSize(2, 0.85, 40.0, 13.0, 4.0, 36.0, 0.50),
        PowerSize(3, 0.95, 60.0, 18.0, 7.0, 47.0, 0.55),
        PowerSize(4, 1.10, 80.0, 26.0, 10.0, 62.0, 0.60),
        PowerSize(5, 1.25, 100.0, 37.0, 14.0, 83.0, 0.65),
        PowerSize(6, 1.40, 120.0, 54.0, 20.0, 116.0, 0.65),
        PowerSize(7, 1.60, 160.0, 87.0, 35.0, 186.0, 0.65),
    )
}
"""EN 1154 Table 1, by size."""

FRICTION_SPEED = 0.01
"""Hinge speed over which the closer's friction turns from one direction to the other, rad/s
(``friction * tanh(velocity / FRICTION_SPEED)``: smooth, so it does not chatter at rest)."""


@dataclass(frozen=True)
class Closer:
    """One closer as fitted to one door."""

    size: int
    """EN 1154 power size."""
    spring_shut: float
    """Spring moment toward shut at 0 rad, N·m."""
    spring_rate: float
    """How much the spring moment falls per rad of opening, N·m/rad."""
    friction: float
    """Internal friction, N·m."""
    sweep_damping: float
    """Closing damping above ``latch_zone``, N·m·s/rad."""
    latch_damping: float
    """Closing damping below ``latch_zone``, N·m·s/rad."""
    latch_zone: float
    """rad."""
    opening_damping: float
    """Opening damping below the back-check angle, N·m·s/rad."""
    back_check_angle: float | None
    """rad; None: no back-check."""
    back_check_damping: float
    """Opening damping past ``back_check_angle``, N·m·s/rad."""

    def spring_moment(self, angle: float) -> float:
        """Spring moment toward shut at ``angle``, N·m."""
        return self.spring_shut - self.spring_rate * angle

    def closing_moment(self, angle: float) -> float:
        """What the closer turns a slowly closing door shut with at ``angle``, N·m."""
        return self.spring_moment(angle) - self.friction

    def opening_moment(self, angle: float) -> float:
        """What it takes to open the door slowly through ``angle`` against the closer, N·m."""
        return self.spring_moment(angle) + self.friction

    def torque(self, angle: float, velocity: float) -> float:
        """Spring and friction torque on the hinge (positive opens), N·m; damping is separate."""
        return -self.spring_moment(angle) - self.friction * math.tanh(velocity / FRICTION_SPEED)

    def damping(self, angle: float, velocity: float) -> float:
        """Hydraulic damping at ``angle`` moving at ``velocity`` (positive opens), N·m·s/rad."""
        if velocity > 0.0:
            if self.back_check_angle is not None and angle > self.back_check_angle:
                return self.back_check_damping
            return self.opening_damping
        return self.latch_damping if angle < self.latch_zone else self.sweep_damping


def draw_closer(rng: np.random.Generator, config: CloserConfig) -> Closer:
    """A closer of a size in ``config.sizes``, inside that size's EN 1154 limits.

    The closing moment is linear in the angle, so its least in each rated band is at the band's
    open end: 4 and 92 degrees. Drawn in order: the size; the efficiency (between the size's least
    and ``config.efficiency_max``; the friction makes it exactly this at 4 degrees, more nearer
    shut); the ratio of the closing moments at 92 and 4 degrees (``config.moment_90_fraction``);
    the closing moment at 4 degrees (``config.strength`` of the way from the size's least to the
    most that keeps the opening moment at 0 degrees, the largest, within the size's limit); then
    the sweep and latch speeds, which set the valves' damping from the closing moment at the
    latch-zone boundary and in the middle of the latch zone. The moment at 92 degrees is raised to
    the size's least where the ratio would put it under.
    """
    size = EN1154_POWER_SIZES[int(rng.integers(config.sizes[0], config.sizes[1] + 1))]
    efficiency = float(rng.uniform(size.efficiency, config.efficiency_max))
    ratio = float(rng.uniform(*config.moment_90_fraction))
    band = OPEN_BAND[1] - SHUT_BAND
    # opening(0) = closing(4 deg) * ((1 - ratio) * 4 deg / band + 1 / efficiency): at most the limit
    strongest = size.opening_moment_max / ((1.0 - ratio) * SHUT_BAND / band + 1.0 / efficiency)
    closing_4 = size.closing_moment_shut + float(rng.uniform(*config.strength)) * (strongest - size.closing_moment_shut)
    closing_92 = max(ratio * closing_4, size.closing_moment_90)
    friction = closing_4 * (1.0 / efficiency - 1.0) / 2.0
    rate = (closing_4 - closing_92) / band
    sweep_speed = float(rng.uniform(*config.sweep_speed))
    latch_speed = float(rng.uniform(*config.latch_speed))

    def closing(angle: float) -> float:
        return closing_4 - rate * (angle - SHUT_BAND)

    return Closer(
        size=size.size,
        spring_shut=closing(0.0) + friction,
        spring_rate=rate,
        friction=friction,
        sweep_damping=closing(config.latch_zone) / sweep_speed,
        latch_damping=closing(config.latch_zone / 2) / latch_speed,
        latch_zone=config.latch_zone,
        opening_damping=config.opening_damping,
        back_check_angle=config.back_check_angle,
        back_check_damping=config.back_check_damping,
    )
