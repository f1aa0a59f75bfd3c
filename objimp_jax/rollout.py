"""The closed loop: controller ticks at their own periods around the physics, on MJX
(batched, ``lax.scan`` over time, ``vmap`` over worlds) and on the MuJoCo C engine (one
world, the reference).

Timing. The physics steps at ``scene.dt``; the object module runs every
``object_every`` steps and the arm modules every ``arm_every`` steps (defaults 22 and 17:
the paper's 2.2 ms and 1.7 ms at a 0.1 ms step), each holding its output between ticks
(zero-order hold). A tick reads the sensors as they are at that step; MuJoCo's sensors
are computed at the start of a step, so a reading lags the state by one physics step,
like a real sampled sensor. When both modules tick at the same step the object module
runs first.

The MJX loop scans over *arm windows* of ``arm_every`` steps. Since the object period is
longer than the arm period, at most one object tick falls in a window: its measurement is
captured at its step and the object module runs on it at the start of the next window,
before the arm module reads its output there — the same order of events as the C loop,
which runs tick by tick.

Object-board latency (MJX loop only). With ``Timing.object_lag = 1`` the object module's
output reaches the arm modules one arm window later than above: the arms of a window use
the output of the object ticks before it, not the one run at its start, so an output is
used 1.7–3.3 ms after its measurement (the paper's object board needs 2.2 ms to compute
one, which puts it at 2.2–3.8 ms; the window is the loop's grain).

Actuation latency (MJX loop only). The torques an arm tick computes are applied at once by
default. With a ``delay`` (physics steps) and a per-window ``jitter`` (physics steps), the
torques of a window's tick reach the motors only from step ``lag = clip(delay + jitter,
0, arm_every - 1)`` of that window; the previous torques are held before: a computation
and bus delay, and a tick instant that wanders from its nominal period.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import Array

from objimp_jax import arm as arm_model
from objimp_jax import arm_mjcf, law, se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.backends import mjx  # MJX (the mujoco-mjx package), imported quietly
from objimp_jax.grasp import FRICTIONLESS, GraspSet
from objimp_jax.objects import ObjectParams
from objimp_jax.params import Gains
from objimp_jax.plant import Scene, Sensed, SensorNoise, actuator_order, add_noise, sense
from objimp_jax.solvers import apply_options
from objimp_jax.tasks import TaskObservation, com_command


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
    arms: arm_model.ArmParams
    g_world: Array
    object_dt: Array


def nominal_controller(scene: Scene, gains: Gains, timing: Timing, dtype: Any = jnp.float32) -> Controller:
    """The controller whose models are the scene's nominal ones."""
    return Controller(
        gains=_cast_floats(gains, dtype),  # its variant_index stays an integer
        obj=_cast_floats(scene.obj_params, dtype),
        grasps=_cast_floats(scene.grasps, dtype),
        arms=_cast_floats(scene.arm_params, dtype),
        g_world=jnp.asarray(scene.g_world, dtype),
        object_dt=jnp.asarray(timing.object_every * scene.dt, dtype),
    )


@pytree_dataclass
class ControllerState:
    """Everything the controller carries between ticks (one world)."""

    obj_state: law.ObjectState
    obj_out: law.ObjectOutput
    cmd: law.Command
    task_state: Any
    tau: Array
    near_singular: Array
    saturated: Array


def measurement(ctrl: Controller, s: Sensed) -> law.Measurement:
    """The object module's measurement: wrist poses and twists from the nominal arm models."""
    R_w, p_w = jax.vmap(arm_model.fk)(ctrl.arms, s.q)
    J = jax.vmap(arm_model.body_jacobian)(ctrl.arms, s.q)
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


def _f_ext_world(s: Sensed, out: law.ObjectOutput) -> Array:
    return se3.block_diag_rot(s.R_world_obj) @ out.F_ext_hat


def init_controller_state(ctrl: Controller, task: Any) -> ControllerState:
    k, d = ctrl.grasps.k, ctrl.grasps.d
    dt = ctrl.g_world.dtype
    z6, zk = jnp.zeros(6, dt), jnp.zeros((k, 6), dt)
    out = law.ObjectOutput(
        Vdot_wrist_d=zk, F_wrist_d=zk, Vdot_c_d=z6, F_imp=z6, delta=z6, F_ext_hat=z6, F_net_d=z6,
        f_meas=jnp.zeros(d, dt), f_int_meas=jnp.zeros(d, dt),
    )  # fmt: skip
    cmd = law.Command(
        R_d=jnp.eye(3, dtype=dt), p_d=jnp.zeros(3, dt), V_d=z6, A_d=z6, F_d=z6, f_int_d=jnp.zeros(d, dt),
        r_obj_contact=jnp.zeros(3, dt),
    )  # fmt: skip
    return ControllerState(
        obj_state=law.init_object_state(ctrl.grasps, dt),
        obj_out=out,
        cmd=cmd,
        task_state=task.init_state(),
        tau=zk,
        near_singular=jnp.zeros((), bool),
        saturated=jnp.zeros((), bool),
    )


PRIME_PASSES = 4


def prime(ctrl: Controller, task: Any, s0: Sensed) -> ControllerState:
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


def object_tick(ctrl: Controller, task: Any, cs: ControllerState, s: Sensed, t: Array) -> ControllerState:
    """One object-module cycle: the task's command, then eq. 11–15."""
    obs = TaskObservation(R_world_obj=s.R_world_obj, p_world_obj=s.p_world_obj, F_ext_world=_f_ext_world(s, cs.obj_out))
    cmd, task_state = task.command(cs.task_state, t, obs)
    out, obj_state = law.object_module(
        ctrl.gains, ctrl.obj, ctrl.grasps, cs.obj_state, measurement(ctrl, s), cmd, ctrl.object_dt, ctrl.g_world
    )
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
    )


@pytree_dataclass
class Record:
    """What is recorded at every arm tick (one world; a trajectory stacks these over time).

    All wrenches are *true* ones from the simulator, world axes, except
    ``grasp_wrench_cmd_w``, the command the true internal wrench is measured against:
    each hand's part ``S_i f_int_d,i`` of the task's commanded internal grasp components
    (grasp-frame axes, taken to world axes at the grasp frame's actual orientation), about
    its grasp point, (k, 6). Only its internal (null-space) part is a command
    (:func:`objimp_jax.metrics.internal_series`); zero where no internal force is
    commanded. ``weld_gap`` is the largest opening of any grasp, m (a frictionless
    contact's across its contact plane only).
    """

    t: Array
    obj_pos: Array
    obj_quat: Array
    obj_pos_cmd: Array
    obj_quat_cmd: Array
    grasp_pos_w: Array
    grasp_wrench_w: Array
    grasp_wrench_cmd_w: Array
    env_wrench_w: Array
    scale: Array
    q: Array
    tau: Array
    f_ext_hat_w: Array
    weld_gap: Array
    in_contact: Array


def _site_pose(site_xpos: Array, site_xmat: Array, i: int) -> tuple[Array, Array]:
    return site_xmat[i].reshape(3, 3), site_xpos[i]


def _grasp_gap(scene: Scene, i: int, R_world_grasp: Array, d_w: Array) -> Array:
    """How far grasp ``i`` has opened, m: the distance of the hand's ``ft`` point from its
    grasp point (``d_w``, world axes), or for a frictionless contact only its part along
    the normal (the hand may slide along the contact plane)."""
    if scene.grasps.kinds[i] != FRICTIONLESS:
        return jnp.linalg.norm(d_w)
    n_w = R_world_grasp @ jnp.asarray(scene.grasps.S_blocks[i][:3, 0], d_w.dtype)
    return jnp.abs(n_w @ d_w)


def commanded_grasp_wrenches(scene: Scene, f_int_d: Array, site_xmat: Array) -> Array:
    """(k, 6) the commanded internal grasp components ``f_int_d`` (d,) as hand wrenches:
    ``S_i f_int_d,i`` in grasp-frame axes, turned to world axes by each grasp site's
    orientation, about its grasp point (see :class:`Record`)."""
    ends = np.cumsum(scene.grasps.dims)
    out = []
    for a, S_i, end, d_i in zip(scene.arms, scene.grasps.S_blocks, ends, scene.grasps.dims, strict=True):
        R_g = site_xmat[a.grasp_site].reshape(3, 3)
        F_g = jnp.asarray(S_i, R_g.dtype) @ f_int_d[end - d_i : end].astype(R_g.dtype)
        out.append(jnp.concatenate([R_g @ F_g[:3], R_g @ F_g[3:]]))
    return jnp.stack(out)


def record(
    scene: Scene, task: Any, cs: ControllerState, s: Sensed, site_xpos: Array, site_xmat: Array, t: Array
) -> Record:
    """Build one record from the plant's arrays (MJX or C).

    The commanded pose is the task's command at the record's own time ``t`` (not the one
    the object module holds since its last tick), so the recorded position error is the
    error against the commanded trajectory itself.
    """
    g_pos, g_wr, gaps = [], [], []
    for i, a in enumerate(scene.arms):
        R_ft, p_ft = _site_pose(site_xpos, site_xmat, a.ft_site)
        R_g, p_g = _site_pose(site_xpos, site_xmat, a.grasp_site)
        f_w, tau_w = R_ft @ s.F_wrist[i, :3], R_ft @ s.F_wrist[i, 3:]
        g_pos.append(p_g)
        g_wr.append(jnp.concatenate([f_w, tau_w + jnp.cross(p_ft - p_g, f_w)]))  # about the grasp point
        gaps.append(_grasp_gap(scene, i, R_g, p_ft - p_g))
    grasp_wrench = jnp.stack(g_wr)
    # The environment's wrench on the object (about its centre): what the scale's load
    # cell measures, pushing up; zero in scenes without one.
    env = jnp.zeros(6, s.scale.dtype).at[2].set(s.scale)
    obs = TaskObservation(R_world_obj=s.R_world_obj, p_world_obj=s.p_world_obj, F_ext_world=_f_ext_world(s, cs.obj_out))
    cmd = task.command(cs.task_state, t, obs)[0]
    R_cmd, p_cmd = com_command(cmd)
    return Record(
        t=t,
        obj_pos=s.p_world_obj,
        obj_quat=se3.rot_to_quat(s.R_world_obj),
        obj_pos_cmd=p_cmd,
        obj_quat_cmd=se3.rot_to_quat(R_cmd),
        grasp_pos_w=jnp.stack(g_pos),
        grasp_wrench_w=grasp_wrench,
        grasp_wrench_cmd_w=commanded_grasp_wrenches(scene, cmd.f_int_d, site_xmat),
        env_wrench_w=env,
        scale=s.scale,
        q=s.q,
        tau=cs.tau,
        f_ext_hat_w=_f_ext_world(s, cs.obj_out),
        weld_gap=jnp.max(jnp.stack(gaps)),
        in_contact=jnp.asarray(getattr(cs.task_state, "in_contact", False)),
    )


@pytree_dataclass
class Rollout:
    """A closed-loop run: records stacked over time (leading axis T, after any batch axes),
    and flags over the whole run."""

    records: Record
    diverged: Array
    near_singular: Array
    saturated: Array


# A NaN or infinity in the state, a grasp that opens by more than DIVERGED_GAP (a
# frictionless contact: off its contact plane; sliding along it is its freedom), or an
# object farther than DIVERGED_ERR from its command marks a world as diverged.
DIVERGED_GAP = 0.01  # m
DIVERGED_ERR = 0.1  # m


def _diverged(qpos: Array, qvel: Array, rec: Record) -> Array:
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel)) & jnp.all(jnp.isfinite(rec.obj_pos))
    far = jnp.linalg.norm(rec.obj_pos - rec.obj_pos_cmd) > DIVERGED_ERR
    return ~finite | (rec.weld_gap > DIVERGED_GAP) | far


def sensors(mx: Any, d: Any) -> Any:
    """``d`` with its sensor readings (``sensordata``) computed, as ``mjx.forward`` computes
    them: position, velocity and acceleration stages (the wrist force/torque sensors are of
    the last, which needs the constraint forces of this step's ``forward``)."""
    return mjx.sensor_acc(mx, mjx.sensor_vel(mx, mjx.sensor_pos(mx, d)))


def step(mx: Any, mx_quiet: Any, d: Any, with_sensors: Array, integrate: Array | bool = True) -> Any:
    """One ``mjx.step`` whose sensors are computed only where ``with_sensors`` and whose
    state advances only where ``integrate`` (else it is ``mjx.forward``): scalars that are
    the same for every world, so that under ``vmap`` they stay branches, not selects.
    ``mx_quiet`` is ``mx`` with the sensors disabled. Every other field equals
    ``mjx.step(mx, d)``'s (``mjx.forward``'s); ``sensordata`` (and the acceleration sensors'
    by-products ``cacc``, ``cfrc_int``, ``cfrc_ext``) keep their last values where skipped."""
    d = mjx.forward(mx_quiet, d)
    d = jax.lax.cond(with_sensors, lambda d: sensors(mx, d), lambda d: d, d)
    it = mx.opt.integrator
    if it == mjx.IntegratorType.EULER:
        advance = mjx.euler
    elif it == mjx.IntegratorType.IMPLICITFAST:
        advance = mjx.implicit
    else:
        name = mjx.IntegratorType(it).name
        raise NotImplementedError(f"integrator {name}: the closed loop integrates Euler or implicitfast")
    if integrate is True:
        return advance(mx, d)
    return jax.lax.cond(integrate, lambda d: advance(mx, d), lambda d: d, d)


def _seeded(carry: Any, inputs: Any) -> Any:
    """``carry`` made to depend on every float input, by adding a zero that reads one
    element of each (``where(False, x, 0)``: zero whatever ``x`` holds, inf and NaN too).
    Under ``vmap`` and ``jvp`` the scan's carry is then batched and carries a tangent from
    the start, and the scan's batching and differentiation rules, which re-transform its
    body until the carry's pattern stops changing, find it in one pass (with the inner
    physics scan's passes nested in each outer one, the passes multiply)."""
    parts = []
    for x in jax.tree_util.tree_leaves(inputs):
        if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) and x.size:
            parts.append(jnp.where(False, jnp.ravel(x)[0], 0).astype(jnp.float32))
    if not parts:
        return carry
    zero = jnp.sum(jnp.stack(parts))

    def seed(x):
        if jnp.issubdtype(x.dtype, jnp.floating) or jnp.issubdtype(x.dtype, jnp.integer):
            return x + zero.astype(x.dtype)
        return x

    return jax.tree_util.tree_map(seed, carry)


def make_mjx_rollout(scene: Scene, timing: Timing, n_windows: int) -> Callable[..., Rollout]:
    """A pure function ``(mx, d0, ctrl, task) -> Rollout`` of one world on MJX.

    Wrap it in ``jax.vmap`` for a batch and ``jax.jit`` to compile; ``n_windows`` arm
    windows of ``timing.arm_every`` steps are simulated.
    """
    if mjx is None:
        raise RuntimeError("mujoco-mjx is not installed")
    act = jnp.asarray(actuator_order(scene))
    offsets = jnp.asarray(timing.object_capture_offsets(n_windows))
    n_inner = timing.arm_every
    object_lag = timing.object_lag
    dt = scene.dt

    def sense_d(d):
        return sense(scene, d.qpos, d.qvel, d.sensordata)

    def run(
        mx,
        d0,
        ctrl: Controller,
        task: Any,
        noise: SensorNoise | None = None,
        key: Array | None = None,
        delay: Array | None = None,
        jitter: Array | None = None,
    ) -> Rollout:
        """One world. ``noise`` (with ``key``) corrupts what the controller reads; ``delay``
        (() int, physics steps) and ``jitter`` ((n_windows,) int, physics steps) delay the
        application of each arm tick's torques (module docstring); without either, torques
        apply at the tick."""
        latency = delay is not None or jitter is not None
        mx_quiet = apply_options(mx, {"disable": ["sensor"]})  # the same model, sensors skipped
        if latency:
            delay = jnp.zeros((), jnp.int32) if delay is None else jnp.asarray(delay, jnp.int32)
            jitter = jnp.zeros(n_windows, jnp.int32) if jitter is None else jnp.asarray(jitter, jnp.int32)
            lags = jnp.clip(delay + jitter, 0, n_inner - 1)
        else:
            lags = jnp.zeros(n_windows, jnp.int32)

        def read(d, step):
            s = sense_d(d)
            return s, s if noise is None else add_noise(s, noise, jax.random.fold_in(key, step))

        cs_init = init_controller_state(ctrl, task)

        def select(flag, a, b):
            return jax.tree_util.tree_map(lambda x, y: jnp.where(flag, x, y), a, b)

        def window(carry, xs):
            d, cs, pending, pend_t, has_pending = carry
            j, off, lag, priming = xs
            t0 = (j * n_inner).astype(d.qpos.dtype) * dt
            s_true, s_now = read(d, j * n_inner)
            # A priming pass (see prime) restarts the controller from its initial state.
            cs = select(priming, cs_init, cs)
            # Object tick: the one captured in the last window, or one falling right now.
            s_obj = select(has_pending, pending, s_now)
            t_obj = jnp.where(has_pending, pend_t, t0)
            cs_new = object_tick(ctrl, task, cs, s_obj, t_obj)
            run_obj = priming | has_pending | (off == 0)
            out_before = cs.obj_out
            cs = select(run_obj, cs_new, cs)
            if object_lag:  # the arms act on the object output from before this window's tick
                late = select(priming, cs.obj_out, out_before)
                cs = arm_tick(ctrl, cs.replace(obj_out=late), s_now).replace(obj_out=cs.obj_out)
            else:
                cs = arm_tick(ctrl, cs, s_now)
            rec = record(scene, task, cs, s_true, d.site_xpos, d.site_xmat, t0)
            cs = select(priming, cs_init.replace(obj_out=cs.obj_out, tau=cs.tau), cs)
            tau_new = cs.tau.reshape(-1).astype(d.ctrl.dtype)
            tau_old = d.ctrl[act]
            if not latency:
                d = d.replace(ctrl=d.ctrl.at[act].set(tau_new))

            def inner(c, i):
                d, pending, pend_t = c
                if latency:
                    d = d.replace(ctrl=d.ctrl.at[act].set(jnp.where(i >= lag, tau_new, tau_old)))
                capture = (i == off) & (off > 0)
                _, s_i = read(d, j * n_inner + i)
                pending = select(capture, s_i, pending)
                pend_t = jnp.where(capture, t0 + i * dt, pend_t)
                # The sensors are read at the start of the next window and at an object
                # capture: only the steps before those compute them. A priming pass is one
                # forward (no time passes) with its sensors.
                read_next = (i == n_inner - 1) | ((off > 0) & (i == off - 1)) | priming
                d = jax.lax.cond(
                    priming & (i > 0), lambda d: d, lambda d: step(mx, mx_quiet, d, read_next, ~priming), d
                )
                return (d, pending, pend_t), None

            (d, pending, pend_t), _ = jax.lax.scan(inner, (d, pending, pend_t), jnp.arange(n_inner))
            bad = _diverged(d.qpos, d.qvel, rec)
            return (d, cs, pending, pend_t, off > 0), (rec, bad)

        # The priming passes run as the scan's first windows, through the same code as the
        # others (one copy of the physics and the law in the program: half its size).
        # The carry takes the dtypes mjx.forward gives (some index fields widen).
        like = jax.eval_shape(mjx.forward, mx, d0)
        d0 = jax.tree_util.tree_map(lambda x, t: jnp.asarray(x, t.dtype), d0, like)
        n = PRIME_PASSES
        xs = (
            jnp.concatenate([jnp.zeros(n, jnp.int32), jnp.arange(n_windows, dtype=jnp.int32)]),
            jnp.concatenate([jnp.full(n, -1, offsets.dtype), offsets]),
            jnp.concatenate([jnp.zeros(n, lags.dtype), lags]),
            jnp.arange(n + n_windows) < n,
        )
        carry = (d0, cs_init, read(d0, 0)[1], jnp.zeros((), d0.qpos.dtype), jnp.zeros((), bool))
        # (tracing a jvp of the vmapped rollout, objimp tune's gradient of fig4: 24 s instead
        # of 31 s on a 2-core CPU, the same numbers)
        carry = _seeded(carry, (mx, d0, ctrl, task, noise, key, delay, jitter))
        (_, cs, _, _, _), (recs, bad) = jax.lax.scan(window, carry, xs)
        recs = jax.tree_util.tree_map(lambda x: x[n:], recs)
        return Rollout(records=recs, diverged=jnp.any(bad[n:]), near_singular=cs.near_singular, saturated=cs.saturated)

    return run


def _over(devices: list[Any], axis: str | None) -> jax.sharding.NamedSharding:
    """Leading axis split over a one-axis ``("worlds",)`` mesh of ``devices``, or (``None``)
    every array whole on each device."""
    mesh = jax.sharding.Mesh(np.array(devices), ("worlds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(axis) if axis else jax.sharding.PartitionSpec())


def shard_worlds(tree: Any, devices: Any = None) -> Any:
    """Spread the leading (world) axis of every leaf over ``devices`` (all local devices by
    default).

    With one device the tree is put on it as it is. With several, the batch size must be a multiple
    of the device count; a ``jax.jit`` of a ``jax.vmap``-ed rollout then runs each device's
    worlds on that device (the computation is partitioned by the inputs' sharding).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if len(devices) == 1:
        return jax.device_put(tree, devices[0])
    n = {x.shape[0] for x in jax.tree_util.tree_leaves(tree)}
    if len(n) != 1 or next(iter(n)) % len(devices):
        raise ValueError(f"world batch sizes {sorted(n)} must be one multiple of the {len(devices)} devices")
    return jax.device_put(tree, _over(devices, "worlds"))


def replicate(tree: Any, devices: Any) -> Any:
    """A copy of ``tree`` on every one of ``devices`` (what all worlds share: model, task),
    to go with a batch spread over them by :func:`shard_worlds`."""
    devices = list(devices)
    if len(devices) == 1:
        return jax.device_put(tree, devices[0])
    return jax.device_put(tree, _over(devices, None))


def home_data(scene: Scene) -> mujoco.MjData:
    """C-engine data at the home keyframe with derived quantities (sensors) computed."""
    d = mujoco.MjData(scene.model)
    d.qpos[:], d.qvel[:] = scene.home_qpos, scene.home_qvel
    mujoco.mj_forward(scene.model, d)
    return d


@dataclasses.dataclass(frozen=True, eq=False)
class _Layout:
    """A scene as a static argument of the C loop's jitted helpers, hashed and compared by
    the addresses that :func:`objimp_jax.plant.sense` and :func:`record` read: scenes of one
    layout (the same scene loaded twice, say) share their compiled helpers."""

    scene: Scene

    def key(self) -> tuple:
        s = self.scene
        arms = tuple(
            (tuple(a.qpos_adr.tolist()), tuple(a.dof_adr.tolist()), a.force_adr, a.torque_adr, a.ft_site, a.grasp_site)
            for a in s.arms
        )
        return s.obj_qpos_adr, s.obj_dof_adr, s.scale_adr, arms

    def __hash__(self) -> int:
        return hash(self.key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Layout) and self.key() == other.key()


# The C loop's controller steps, jitted once at module level: each compiles once per
# layout, argument structure and dtype, not again on every call of run_c.
@functools.partial(jax.jit, static_argnums=0)
def _c_sense(layout: _Layout, qpos: Array, qvel: Array, sensordata: Array) -> Sensed:
    return sense(layout.scene, qpos, qvel, sensordata)


@functools.partial(jax.jit, static_argnums=0)
def _c_record(layout: _Layout, task: Any, cs: ControllerState, s: Sensed, site_xpos: Array, site_xmat: Array, t: Array):
    return record(layout.scene, task, cs, s, site_xpos, site_xmat, t)


_c_noise = jax.jit(add_noise)
# The controller's steps, (object_tick, arm_tick, prime): with XLA's options for DH arm
# models, and with those an MJCF arm model needs (arm_mjcf.jit).
_STEP_FNS = (object_tick, arm_tick, prime)
_C_STEPS = {False: tuple(jax.jit(f) for f in _STEP_FNS), True: tuple(arm_mjcf.jit(f) for f in _STEP_FNS)}


def run_c(
    scene: Scene,
    ctrl: Controller,
    task: Any,
    timing: Timing,
    n_windows: int,
    noise: SensorNoise | None = None,
    key: Array | None = None,
) -> Rollout:
    """The same closed loop on the MuJoCo C engine (``mujoco.mj_step``), one world.

    The controller is the same jitted JAX code as in the MJX loop, with the same noise
    stream for the same ``key``; only the physics differs. Its jitted steps compile once
    per scene layout and argument shapes (a second call compiles nothing). The object-board latency
    (``timing.object_lag``) is the MJX loop's only.
    """
    if timing.object_lag:
        raise ValueError("the object-board latency (object_lag) is simulated in the MJX loop only")
    m = scene.model
    d = home_data(scene)
    act = actuator_order(scene)
    layout = _Layout(scene)
    _c_object_tick, _c_arm_tick, _c_prime = _C_STEPS[arm_mjcf.holds_mjcf_arm(ctrl)]

    def sense_j(qp, qv, sd, step=0):
        s = _c_sense(layout, qp, qv, sd)
        return (s, s) if noise is None else (s, _c_noise(s, noise, jax.random.fold_in(key, step)))

    dtype = ctrl.g_world.dtype
    for _ in range(PRIME_PASSES):
        cs = _c_prime(ctrl, task, sense_j(*(jnp.asarray(x, dtype) for x in (d.qpos, d.qvel, d.sensordata)))[1])
        d.ctrl[act] = np.asarray(cs.tau).reshape(-1)
        mujoco.mj_forward(m, d)
    recs, bad = [], False
    for step in range(n_windows * timing.arm_every):
        t = jnp.asarray(step * scene.dt, dtype)
        obj_tick, arm_tick_now = step % timing.object_every == 0, step % timing.arm_every == 0
        if obj_tick or arm_tick_now:
            s_true, s = sense_j(*(jnp.asarray(x, dtype) for x in (d.qpos, d.qvel, d.sensordata)), step)
            if obj_tick:
                cs = _c_object_tick(ctrl, task, cs, s, t)
            if arm_tick_now:
                cs = _c_arm_tick(ctrl, cs, s)
                r = _c_record(
                    layout, task, cs, s_true, jnp.asarray(d.site_xpos, dtype), jnp.asarray(d.site_xmat, dtype), t
                )
                recs.append(r)
                bad = bad or bool(_diverged(jnp.asarray(d.qpos), jnp.asarray(d.qvel), r))
                d.ctrl[act] = np.asarray(cs.tau).reshape(-1)
        mujoco.mj_step(m, d)
    # Stacked on the host: a device stack of T arrays would compile once per horizon.
    stacked = jax.tree_util.tree_map(lambda *x: jnp.asarray(np.stack([np.asarray(v) for v in x])), *recs)
    return Rollout(records=stacked, diverged=jnp.asarray(bad), near_singular=cs.near_singular, saturated=cs.saturated)


def mjx_home(scene: Scene, dtype: Any = jnp.float32):
    """``(mx, d0)``: the MJX model and the home state, in ``dtype``."""
    mx = mjx.put_model(scene.model)
    d0 = mjx.put_data(scene.model, home_data(scene))
    # astype keeps the model's numpy fields numpy (MJX indexes with them at trace time)
    cast = lambda t: jax.tree_util.tree_map(  # noqa: E731
        lambda x: x.astype(dtype) if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) else x, t
    )
    return cast(mx), cast(d0)


def _cast_floats(tree: Any, dtype: Any) -> Any:
    """``tree`` as JAX arrays, its floating-point leaves in ``dtype``; integer leaves keep
    their type."""

    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree_util.tree_map(cast, tree)


__all__ = [
    "Controller",
    "ControllerState",
    "Record",
    "Rollout",
    "Timing",
    "arm_tick",
    "commanded_grasp_wrenches",
    "home_data",
    "init_controller_state",
    "make_mjx_rollout",
    "measurement",
    "mjx_home",
    "nominal_controller",
    "object_tick",
    "record",
    "replicate",
    "run_c",
    "sensors",
    "shard_worlds",
    "step",
]
