"""The controller of one world: its nominal models, its state, and the object and arm
modules' ticks (eq. 11-16) on a reading of the plant's sensors.

The loops (:mod:`objimp_jax.mjx_loop`, :mod:`objimp_jax.c_loop`) call these at the modules'
periods (:class:`Timing`) and hold each module's output between its ticks (zero-order hold).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax import arm as arm_model
from objimp_jax import law, se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.grasp import GraspSet
from objimp_jax.objects import ObjectParams
from objimp_jax.params import Gains
from objimp_jax.plant import Scene, Sensed
from objimp_jax.tasks import Task, TaskObservation


@dataclasses.dataclass(frozen=True)
class Timing:
    """Module periods in physics steps.

    The default is the paper's hardware: object module every 22 steps (2.2 ms), arm modules
    every 17 (1.7 ms). ``single_rate(n)`` runs both every ``n`` steps, in the same cycle
    (object first): cheaper to trace and to run for sweeps, but it changes the loop the
    paper ran — the arms no longer run faster than the object module and the two are never
    out of phase, so delays (and with them the force loop's stability margin on stiff
    contact) differ from a faithful reproduction.
    """

    object_every: int = 22
    arm_every: int = 17
    object_lag: int = 0  # arm windows (0 or 1) by which the object output reaches the arms late

    def __post_init__(self):
        if self.object_every < self.arm_every:
            raise ValueError("the object period must not be shorter than the arm period")
        if self.object_lag not in (0, 1):
            raise ValueError("the object lag is 0 or 1 arm windows")

    def key(self) -> list[int]:
        """What of the timing shapes a compiled rollout (for program keys)."""
        return [self.object_every, self.arm_every, self.object_lag]

    def windows(self, duration: float, dt: float) -> int:
        """The arm windows of a run of ``duration`` s at physics step ``dt`` (at least one)."""
        return max(1, round(duration / (self.arm_every * dt)))

    @staticmethod
    def single_rate(n: int) -> Timing:
        return Timing(object_every=n, arm_every=n)

    def object_capture_offsets(self, n_windows: int) -> np.ndarray:
        """(n_windows,) the step within each arm window where an object tick falls, or -1."""
        out = np.full(n_windows, -1)
        for s in range(0, n_windows * self.arm_every, self.object_every):
            out[s // self.arm_every] = s % self.arm_every
        return out


@pytree_dataclass
class Controller:
    """The controller: gains plus its own nominal models (they may differ from the plant).

    Attributes:
      gains: the law's gains.
      obj: nominal object mass and inertia.
      grasps: nominal grasp set.
      arms: nominal arm models, stacked over arms (leading axis k).
      g_world: (3,) gravity as the controller believes it.
      object_dt: () the object module's period, s (integrates the internal-force PI).
    """

    gains: Gains
    obj: ObjectParams
    grasps: GraspSet
    arms: arm_model.ArmModel
    g_world: Array
    object_dt: Array


def nominal_controller(scene: Scene, gains: Gains, timing: Timing, dtype: Any = jnp.float32) -> Controller:
    """The controller whose models are the scene's nominal ones."""
    return Controller(
        gains=cast_floats(gains, dtype),  # its variant_index stays an integer
        obj=cast_floats(scene.nominal.obj, dtype),
        grasps=cast_floats(scene.nominal.grasps, dtype),
        arms=cast_floats(scene.nominal.arms, dtype),
        g_world=jnp.asarray(scene.nominal.g_world, dtype),
        object_dt=jnp.asarray(timing.object_every * scene.dt, dtype),
    )


@pytree_dataclass
class ControllerState:
    """Everything the controller carries between ticks (one world)."""

    obj_state: law.ObjectState
    obj_out: law.ObjectOutput
    cmd: law.Command
    task_state: Any  # the task's own (Task.init_state)
    tau: Array
    near_singular: Array
    saturated: Array
    self_motion: Array  # (k, 2): each arm's self-motion speed and posture error, last arm tick


def law_model(ctrl: Controller) -> law.LawModel:
    """What the object module reads of the controller: gains, nominal object and grasps, gravity, period."""
    return law.LawModel(gains=ctrl.gains, obj=ctrl.obj, grasps=ctrl.grasps, g_world=ctrl.g_world, dt=ctrl.object_dt)


def measurement(ctrl: Controller, s: Sensed) -> law.Measurement:
    """The object module's measurement: wrist poses and twists from the nominal arm models."""
    R_w, p_w = jax.vmap(lambda a, q: a.fk(q))(ctrl.arms, s.q)
    J = jax.vmap(lambda a, q: a.body_jacobian(q))(ctrl.arms, s.q)
    V_w = jnp.einsum("kij,kj->ki", J, s.qd)
    return law.Measurement(
        R_world_obj=s.R_world_obj,
        p_world_obj=s.p_world_obj,
        V_obj=s.V_obj,
        R_world_wrist=R_w,
        p_world_wrist=p_w,
        V_wrist=V_w,
        F_wrist=s.F_wrist,
    )


def f_ext_world(s: Sensed, out: law.ObjectOutput) -> Array:
    """The external-force estimate (eq. 15's ``F_ext_hat``, object axes) in world axes."""
    return se3.block_diag_rot(s.R_world_obj) @ out.F_ext_hat


def init_controller_state(ctrl: Controller, task: Task) -> ControllerState:
    """The controller's state before its first tick: zero outputs, command and torques."""
    k, d = ctrl.grasps.k, ctrl.grasps.d
    dtype = ctrl.g_world.dtype
    z6, zk = jnp.zeros(6, dtype), jnp.zeros((k, 6), dtype)
    out = law.ObjectOutput(
        Vdot_wrist_d=zk, F_wrist_d=zk, Vdot_c_d=z6, F_imp=z6, delta=z6, F_ext_hat=z6, F_net_d=z6,
        f_meas=jnp.zeros(d, dtype), f_int_meas=jnp.zeros(d, dtype),
    )  # fmt: skip
    cmd = law.Command(
        R_d=jnp.eye(3, dtype=dtype), p_d=jnp.zeros(3, dtype), V_d=z6, A_d=z6, F_d=z6, f_int_d=jnp.zeros(d, dtype),
        r_obj_contact=jnp.zeros(3, dtype),
    )  # fmt: skip
    return ControllerState(
        obj_state=law.init_object_state(ctrl.grasps, dtype),
        obj_out=out,
        cmd=cmd,
        task_state=task.init_state(),
        tau=jnp.zeros(ctrl.arms.tau_max.shape, dtype),  # (k, n): n joints per arm
        near_singular=jnp.zeros((), bool),
        saturated=jnp.zeros((), bool),
        self_motion=jnp.zeros((k, 2), dtype),
    )


PRIME_PASSES = 4


def prime(ctrl: Controller, task: Task, s0: Sensed) -> ControllerState:
    """The controller state at t = 0, holding torques included.

    The plant starts at rest at its home pose with the controller already holding it: one
    object and arm tick on the home reading give the initial torques (the module's memory
    stays fresh). The loops apply these torques and recompute the sensors, ``PRIME_PASSES``
    times (the first reading is of an unheld plant; each pass shrinks the error of the
    external-force estimate by about m / (m + arm inertia)), before the first real tick.
    """
    cs = init_controller_state(ctrl, task)
    held = arm_tick(ctrl, object_tick(ctrl, task, cs, s0, jnp.zeros((), ctrl.g_world.dtype)), s0)
    return cs.replace(obj_out=held.obj_out, tau=held.tau)


def object_tick(ctrl: Controller, task: Task, cs: ControllerState, s: Sensed, t: Array) -> ControllerState:
    """One object-module cycle: the task's command, then eq. 11–15."""
    obs = TaskObservation(R_world_obj=s.R_world_obj, p_world_obj=s.p_world_obj, F_ext_world=f_ext_world(s, cs.obj_out))
    cmd, task_state = task.command(cs.task_state, t, obs)
    out, obj_state = law.object_module(law_model(ctrl), cs.obj_state, measurement(ctrl, s), cmd)
    return cs.replace(obj_state=obj_state, obj_out=out, cmd=cmd, task_state=task_state)


def arm_tick(ctrl: Controller, cs: ControllerState, s: Sensed) -> ControllerState:
    """One cycle of every arm module (eq. 16), on the object module's held outputs."""
    out = jax.vmap(law.arm_module, in_axes=(None, 0, 0, 0, 0, 0))(
        ctrl.gains, ctrl.arms, s.q, s.qd, cs.obj_out.Vdot_wrist_d, cs.obj_out.F_wrist_d
    )
    return cs.replace(
        tau=out.tau,
        near_singular=cs.near_singular | jnp.any(out.near_singular),
        saturated=cs.saturated | jnp.any(out.saturated),
        self_motion=out.self_motion,
    )


def cast_floats(tree: Any, dtype: Any) -> Any:
    """``tree`` as JAX arrays, its floating-point leaves in ``dtype``; integer leaves keep
    their type."""

    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree_util.tree_map(cast, tree)
