"""Model predictive control of the nonholonomic base, solved with OSQP.

The base is a unicycle: pose ``(x, y, yaw)`` in m, m, rad; command ``u = (v, omega)`` in m/s, rad/s.
Around a reference trajectory ``(x_r, y_r, yaw_r, v_r, omega_r)`` sampled every ``dt`` seconds, the
pose error ``e = pose - pose_r`` (yaw wrapped) and the input error ``du = u - u_r`` follow the linear
time-varying model

    e[k+1] = A_k e[k] + B_k du[k]
    A_k = [[1, 0, -v_r sin(yaw_r) dt], [0, 1, v_r cos(yaw_r) dt], [0, 0, 1]]
    B_k = [[cos(yaw_r) dt, 0], [sin(yaw_r) dt, 0], [0, dt]]

With a command delay of d > 0 control periods (the robot's actuation latency) the commands of the
last d steps have not run yet when a new one is planned: :meth:`BaseMPC.predicted` gives the pose
the unicycle reaches under them from the measured one, and the expert plans (this MPC included)
from that pose.

Every control step solves one quadratic program over the horizon N: a tracking cost on ``e``, an
effort cost on ``du``, hard limits on ``u`` and on its change per step. The constraint matrix keeps
one sparsity pattern for the whole run (entries that happen to be zero, such as ``sin(yaw_r) = 0``,
stay as explicit zeros) so that ``update(Ax=...)`` can refresh it and the solver stays warm-started.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sparse

from doorpass.expert.base_paths import ReferencePath
from doorpass.expert.config import BaseMPCConfig
from doorpass.expert.geometry import wrap_angle

NX = 3  # pose error (ex, ey, eyaw)
NU = 2  # input error (dv, domega)


@dataclass
class BaseCommand:
    """One MPC step's result."""

    v: float
    """Forward speed command, m/s."""
    omega: float
    """Turning rate command, rad/s."""
    solved: bool
    """False when OSQP did not converge and the command is the braking fallback."""
    tracking_error: float
    """Distance from the base to the reference sample it is tracking, m."""


class BaseMPC:
    """Tracks :class:`ReferencePath` objects with a warm-started OSQP problem of fixed sparsity."""

    def __init__(self, config: BaseMPCConfig, dt: float, command_delay: int = 0) -> None:
        self.config = config
        self.dt = dt
        self.command_delay = command_delay
        """Control periods between a command and its execution."""
        n = config.horizon
        self._n = n
        self._nz = NX * (n + 1) + NU * n
        self._u_prev = np.zeros(NU)
        self._pending: deque[np.ndarray] = deque()
        """The last ``command_delay`` commands, oldest first: issued, not yet executed."""
        self._path: ReferencePath | None = None
        self._progress = 0
        self.reset()

    # -- problem structure -------------------------------------------------------------------
    def _x(self, k: int) -> int:
        return NX * k

    def _u(self, k: int) -> int:
        return NX * (self._n + 1) + NU * k

    def _build(self) -> None:
        c, n = self.config, self._n
        q_stage = np.array([c.position_weight, c.position_weight, c.yaw_weight])
        r_stage = np.array([c.speed_weight, c.turn_weight])
        p_diag = np.concatenate(
            [np.tile(q_stage, n), c.terminal_factor * q_stage, np.tile(r_stage, n)]
        )
        self._p = sparse.diags(p_diag, format="csc")

        rows, cols, vals = [], [], []
        # which triplets carry the reference-dependent entries: (triplet index, k, kind)
        self._var_slots: list[tuple[int, int, str]] = []

        def add(r: int, col: int, v: float, kind: str | None = None, k: int = 0) -> None:
            if kind is not None:
                self._var_slots.append((len(vals), k, kind))
            rows.append(r)
            cols.append(col)
            vals.append(v)

        row = 0
        for i in range(NX):  # e[0] = measured error
            add(row + i, self._x(0) + i, 1.0)
        row += NX
        dt = self.dt
        for k in range(n):  # A_k e[k] + B_k du[k] - e[k+1] = 0
            xk, uk, xn = self._x(k), self._u(k), self._x(k + 1)
            add(row, xk, 1.0)
            add(row, xk + 2, 0.0, "a02", k)
            add(row, uk, 0.0, "b00", k)
            add(row, xn, -1.0)
            add(row + 1, xk + 1, 1.0)
            add(row + 1, xk + 2, 0.0, "a12", k)
            add(row + 1, uk, 0.0, "b10", k)
            add(row + 1, xn + 1, -1.0)
            add(row + 2, xk + 2, 1.0)
            add(row + 2, uk + 1, dt)
            add(row + 2, xn + 2, -1.0)
            row += NX
        self._box_row = row
        for k in range(n):  # u_min - u_r <= du[k] <= u_max - u_r
            add(row, self._u(k), 1.0)
            add(row + 1, self._u(k) + 1, 1.0)
            row += NU
        self._rate_row = row
        for k in range(n):  # limits on the change of u per step
            add(row, self._u(k), 1.0)
            add(row + 1, self._u(k) + 1, 1.0)
            if k > 0:
                add(row, self._u(k - 1), -1.0)
                add(row + 1, self._u(k - 1) + 1, -1.0)
            row += NU
        self._rows = row
        nnz = len(vals)
        # CSC order of the triplets, found with placeholders so no explicit zero is dropped
        order = sparse.coo_matrix(
            (np.arange(1, nnz + 1, dtype=float), (rows, cols)), shape=(row, self._nz)
        ).tocsc()
        self._csc_from_triplet = order.data.astype(np.int64) - 1
        self._triplet_values = np.asarray(vals)
        self._a = order.copy()
        self._a.data = self._triplet_values[self._csc_from_triplet]
        self._slot_index = np.array([s[0] for s in self._var_slots])
        self._slot_k = np.array([s[1] for s in self._var_slots])
        self._slot_kind = np.array([s[2] for s in self._var_slots])

        self._solver = osqp.OSQP()
        self._solver.setup(
            self._p,
            np.zeros(self._nz),
            self._a,
            np.zeros(row),
            np.zeros(row),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=4000,
        )

    # -- tracking ----------------------------------------------------------------------------
    def follow(self, path: ReferencePath) -> None:
        """Start tracking ``path`` from its first sample (keeps the last command for rate limits)."""
        if abs(path.dt - self.dt) > 1e-9:
            raise ValueError(f"path sampled every {path.dt} s, MPC runs every {self.dt} s")
        self._path = path
        self._progress = 0

    @property
    def path(self) -> ReferencePath | None:
        return self._path

    def remaining_steps(self) -> int:
        """Reference samples left before the goal of the current path (0 when at or past it)."""
        if self._path is None:
            return 0
        return max(len(self._path) - 1 - self._progress, 0)

    def stop(self) -> None:
        """Forget the path and brake to rest within the rate limits."""
        self._path = None
        self._progress = 0

    def reset(self, last_command: tuple[float, float] = (0.0, 0.0)) -> None:
        """Forget the path and the solver's warm start (a new episode plans as a new MPC would);
        ``last_command`` is what the base is doing now (for the rate limits)."""
        self._path = None
        self._progress = 0
        self._u_prev = np.asarray(last_command, dtype=float)
        delay = self.command_delay
        self._pending = deque([self._u_prev.copy() for _ in range(delay)], maxlen=delay)
        self._build()

    def step(self, pose: np.ndarray) -> BaseCommand:
        """Command for the base at ``pose`` (x, y, yaw) when the command is executed (with a command
        delay: :meth:`predicted`); brakes to rest when no path is set."""
        command = self._command(pose)
        if self._pending.maxlen:
            self._pending.append(np.array([command.v, command.omega]))
        return command

    def predicted(self, pose: np.ndarray) -> np.ndarray:
        """Measured ``pose`` (3,) carried forward through the commands still on their way, ``dt`` each:
        where the base will be when the next command runs (``pose`` itself without a delay)."""
        x, y, yaw = (float(value) for value in pose[:3])
        for v, omega in self._pending:
            x, y = x + v * np.cos(yaw) * self.dt, y + v * np.sin(yaw) * self.dt
            yaw += omega * self.dt
        return np.array([x, y, yaw])

    def _command(self, pose: np.ndarray) -> BaseCommand:
        if self._path is None:
            return self._brake(0.0)
        ref = self._path.window(self._progress, self._n + 1)
        error = np.array(
            [pose[0] - ref[0, 0], pose[1] - ref[0, 1], float(wrap_angle(pose[2] - ref[0, 2]))]
        )
        distance = float(np.hypot(error[0], error[1]))
        command = self._solve(error, ref)
        # the reference waits for a base that has fallen behind it along the path (a door that
        # resists, a turn not yet made); sideways offsets do not stop it, the MPC removes them
        direction = np.sign(ref[0, 3]) * np.array([np.cos(ref[0, 2]), np.sin(ref[0, 2])])
        behind = -float(direction @ error[:2])
        lagging = behind > self.config.pause_distance or abs(error[2]) > self.config.pause_yaw
        if not lagging and self._progress < len(self._path) - 1:
            self._progress += 1
        if command is None:
            return self._brake(distance)
        self._u_prev = command
        return BaseCommand(float(command[0]), float(command[1]), True, distance)

    def _solve(self, error: np.ndarray, ref: np.ndarray) -> np.ndarray | None:
        c, n, dt = self.config, self._n, self.dt
        yaw_r, v_r = ref[:n, 2], ref[:n, 3]
        u_ref = ref[:n, 3:5]
        per_kind = {
            "a02": -v_r * np.sin(yaw_r) * dt,
            "a12": v_r * np.cos(yaw_r) * dt,
            "b00": np.cos(yaw_r) * dt,
            "b10": np.sin(yaw_r) * dt,
        }
        values = self._triplet_values
        for kind, column in per_kind.items():
            mask = self._slot_kind == kind
            values[self._slot_index[mask]] = column[self._slot_k[mask]]
        ax = values[self._csc_from_triplet]

        u_max = np.array([c.max_speed, c.max_turn_rate])
        du_max = np.array([c.max_accel, c.max_turn_accel]) * dt
        lower = np.zeros(self._rows)
        upper = np.zeros(self._rows)
        lower[:NX] = upper[:NX] = error
        box = slice(self._box_row, self._rate_row)
        lower[box] = (-u_max - u_ref).ravel()
        upper[box] = (u_max - u_ref).ravel()
        ref_change = np.vstack([u_ref[:1] - self._u_prev, np.diff(u_ref, axis=0)])
        rate = slice(self._rate_row, self._rows)
        lower[rate] = (-du_max - ref_change).ravel()
        upper[rate] = (du_max - ref_change).ravel()

        self._solver.update(Ax=ax, l=lower, u=upper)
        result = self._solver.solve(raise_error=False)
        if result.info.status_val not in (
            osqp.SolverStatus.OSQP_SOLVED,
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
        ):
            return None
        du0 = result.x[self._u(0) : self._u(0) + NU]
        command = u_ref[0] + du0
        # the solver's tolerance can leave the command a hair outside the limits
        command = np.clip(command, self._u_prev - du_max, self._u_prev + du_max)
        return np.clip(command, -u_max, u_max)

    def _brake(self, distance: float) -> BaseCommand:
        du_max = np.array([self.config.max_accel, self.config.max_turn_accel]) * self.dt
        command = self._u_prev - np.clip(self._u_prev, -du_max, du_max)
        self._u_prev = command
        return BaseCommand(float(command[0]), float(command[1]), self._path is None, distance)
