"""Inverse kinematics of both arms and the lift with mink, on the simulation's own model.

Each control step the IK starts from its last solution (the joint targets it commanded), takes the
measured base pose, door and fingers from the simulator, and moves the arm and lift joints so the
two tool-centre frames (``<arm>_tcp``) approach their scheduled targets. Every joint that is not an
arm or lift joint is frozen: in particular the base, which belongs to the MPC (a free base in IK
drifts sideways, which a differential drive cannot do). Limits: joint ranges, joint speeds, and
collision avoidance between the two arms and between each arm and the door frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from doorpass.expert.config import IKConfig
from doorpass.layout import ARM_JOINTS, ARMS
from doorpass.sim import names


@dataclass
class IKResult:
    """One control step of IK."""

    lift: float
    """Lift target, m."""
    arms: dict[str, np.ndarray]
    """Arm name -> (6,) joint targets, rad."""
    position_error: dict[str, float]
    """Arm name -> distance left between its TCP and its target after the solve, m."""
    solved: bool
    """False when the QP failed; the targets are then the previous ones (the arms hold)."""


def _colliding_geoms(model: mujoco.MjModel, body_ids: list[int]) -> list[int]:
    """Ids of the geoms on ``body_ids`` that take part in collisions (contype or conaffinity set)."""
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] in body_ids and model.geom_contype[g] | model.geom_conaffinity[g]]


def _body_geoms(model: mujoco.MjModel, body_names: tuple[str, ...]) -> list[int]:
    return _colliding_geoms(model, [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in body_names])


def _subtree_geoms(model: mujoco.MjModel, root: str) -> list[int]:
    root_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root)
    return _colliding_geoms(model, [b for b in range(model.nbody) if _descends(model, b, root_id)])


def _descends(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return root == 0


class DualArmIK:
    """mink IK over the arm and lift joints of the sim model; see the module docstring."""

    def __init__(self, model: mujoco.MjModel, config: IKConfig, dt: float) -> None:
        self.model = model
        self.config = config
        self.dt = dt
        self.configuration = mink.Configuration(model)
        joint = lambda name: model.joint(name)  # noqa: E731
        self._arm_qpos = {arm: np.array([joint(j).qposadr[0] for j in names.arm_joints(arm)]) for arm in ARMS}
        self._arm_dofs = {arm: np.array([joint(j).dofadr[0] for j in names.arm_joints(arm)]) for arm in ARMS}
        self._lift_qpos = int(joint(names.LIFT_JOINT).qposadr[0])
        self._lift_dof = int(joint(names.LIFT_JOINT).dofadr[0])
        controlled = {self._lift_dof, *np.concatenate(list(self._arm_dofs.values())).tolist()}
        frozen = [d for d in range(model.nv) if d not in controlled]
        # joints the IK must leave alone: base (MPC), door and handle (the world), fingers (grasp)
        self._freeze = mink.DofFreezingTask(model, dof_indices=frozen)

        self.tasks = {
            arm: mink.FrameTask(
                names.tcp_site(arm),
                "site",
                position_cost=config.position_cost,
                orientation_cost=config.orientation_cost,
                lm_damping=1.0,
            )
            for arm in ARMS
        }
        posture_cost = np.zeros(model.nv)
        posture_cost[list(controlled)] = config.posture_cost
        posture_cost[self._lift_dof] = config.lift_posture_cost
        self._posture_cost = posture_cost
        self.posture = mink.PostureTask(model, cost=posture_cost)

        velocities = {j: config.max_joint_speed for arm in ARMS for j in names.arm_joints(arm)}
        velocities[names.LIFT_JOINT] = config.max_lift_speed
        hands = {arm: (names.gripper_body(arm),) + names.finger_bodies(arm) for arm in ARMS}
        links = {arm: names.arm_bodies(arm)[1:ARM_JOINTS] for arm in ARMS}  # link2 .. link6
        # the arms keep apart (hands included); their links keep off the wall, frame and leaf
        # (the hands are meant to touch the handle and the leaf)
        obstacles = _subtree_geoms(model, names.WALL_BODY) + _body_geoms(model, (names.DOOR_BODY,))
        pairs = [(_body_geoms(model, links["left"] + hands["left"]), _body_geoms(model, links["right"] + hands["right"]))]
        pairs += [(_body_geoms(model, links[arm]), obstacles) for arm in ARMS]
        self.limits = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, velocities),
            mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=pairs,
                minimum_distance_from_collisions=config.collision_margin,
                collision_detection_distance=config.collision_detection,
            ),
        ]
        self._q = None
        # frozen joints slightly past their range (a door leaning on its stop) would make the
        # configuration limit infeasible: the IK sees them clipped into range
        one_dof = (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE))
        limited = [j for j in range(model.njnt) if model.jnt_limited[j] and model.jnt_type[j] in one_dof]
        self._limited_qpos = np.array([model.jnt_qposadr[j] for j in limited], dtype=int)
        self._limited_low = np.array([model.jnt_range[j, 0] for j in limited])
        self._limited_high = np.array([model.jnt_range[j, 1] for j in limited])

    def reset(self, qpos: np.ndarray) -> None:
        """Start from the measured configuration ``qpos`` (nq,): the next solve integrates from it,
        and :meth:`tcp_pose` gives the measured TCP poses until then."""
        self._q = np.array(qpos, dtype=float)
        self._q[self._limited_qpos] = np.clip(self._q[self._limited_qpos], self._limited_low, self._limited_high)
        self.configuration.update(qpos)

    def arm_angles(self, qpos: np.ndarray) -> dict[str, np.ndarray]:
        """Arm name -> (6,) joint angles (rad) in the configuration ``qpos`` (nq,), copied."""
        return {arm: np.array(qpos[self._arm_qpos[arm]], dtype=float) for arm in ARMS}

    def tcp_pose(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """World (position (3,), rotation (3, 3)) of ``arm``'s TCP in the IK's current solution."""
        transform = self.configuration.get_transform_frame_to_world(names.tcp_site(arm), "site")
        return transform.translation().copy(), transform.rotation().as_matrix().copy()

    def solve(
        self,
        qpos: np.ndarray,
        targets: dict[str, tuple[np.ndarray, np.ndarray]],
        posture: dict[str, np.ndarray],
        lift: float,
        orientation_weights: dict[str, np.ndarray] | None = None,
        joint_space: frozenset[str] = frozenset(),
    ) -> IKResult:
        """Joint targets moving each TCP toward ``targets[arm] = (position (3,), rotation (3, 3))``.

        ``qpos`` (nq,) is the measured configuration (base, door, fingers are taken from it);
        ``posture[arm]`` (6,) and ``lift`` (m) are the preferred joint values of the stage;
        ``orientation_weights[arm]`` (3,) scales the orientation cost about the TCP's own x, y, z
        axes (0 leaves a rotation free, e.g. about the closing axis when grasping a lever).
        Arms in ``joint_space`` ignore their target and move straight to their posture (folding,
        unfolding: large moves that task-space IK would get stuck in).
        """
        q = self._q.copy()
        keep = np.ones(self.model.nq, dtype=bool)
        keep[self._lift_qpos] = False
        for arm in ARMS:
            keep[self._arm_qpos[arm]] = False
        q[keep] = qpos[keep]
        q[self._limited_qpos] = np.clip(q[self._limited_qpos], self._limited_low, self._limited_high)
        self.configuration.update(q)
        q_posture = q.copy()
        q_posture[self._lift_qpos] = lift
        for arm in ARMS:
            q_posture[self._arm_qpos[arm]] = posture[arm]
        self.posture.set_target(q_posture)
        cost = self._posture_cost.copy()
        for arm in ARMS:
            weights = np.ones(3) if orientation_weights is None else orientation_weights.get(arm, np.ones(3))
            if arm in joint_space:
                self.tasks[arm].set_position_cost(0.0)
                self.tasks[arm].set_orientation_cost(0.0)
                cost[self._arm_dofs[arm]] = self.config.joint_space_cost
            else:
                self.tasks[arm].set_position_cost(self.config.position_cost)
                self.tasks[arm].set_orientation_cost(self.config.orientation_cost * np.asarray(weights, float))
        self.posture.set_cost(cost)
        for arm, (position, rotation) in targets.items():
            self.tasks[arm].set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rotation), position))
        tasks = [*self.tasks.values(), self.posture]
        solved = True
        step_dt = self.dt / self.config.iterations
        for _ in range(self.config.iterations):
            try:
                velocity = mink.solve_ik(
                    self.configuration,
                    tasks,
                    step_dt,
                    "daqp",
                    damping=self.config.damping,
                    limits=self.limits,
                    constraints=[self._freeze],
                )
            except mink.exceptions.NoSolutionFound:
                solved = False
                break
            self.configuration.integrate_inplace(velocity, step_dt)
        if solved:
            self._q = self.configuration.q.copy()
        else:
            self.configuration.update(self._q)
        errors = {
            arm: float(np.linalg.norm(self.tcp_pose(arm)[0] - targets[arm][0])) for arm in targets
        }
        return IKResult(
            lift=float(self._q[self._lift_qpos]),
            arms={arm: self._q[self._arm_qpos[arm]].copy() for arm in ARMS},
            position_error=errors,
            solved=solved,
        )
