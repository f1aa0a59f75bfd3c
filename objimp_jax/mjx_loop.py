"""The closed loop on MJX, one world (``vmap`` it for a batch): ``lax.scan`` over arm windows,
each a pipeline of stages as MJX writes its own: read the sensors, tick the controller,
record, hold the torques, step the physics.

Timing. The physics steps at ``scene.dt``; the object module runs every
``object_every`` steps and the arm modules every ``arm_every`` steps (defaults 22 and 17:
the paper's 2.2 ms and 1.7 ms at a 0.1 ms step), each holding its output between ticks
(zero-order hold). A tick reads the sensors as they are at that step; MuJoCo's sensors
are computed at the start of a step, so a reading lags the state by one physics step,
like a real sampled sensor. When both modules tick at the same step the object module
runs first.

The loop scans over *arm windows* of ``arm_every`` steps. Since the object period is
longer than the arm period, at most one object tick falls in a window: its measurement is
captured at its step and the object module runs on it at the start of the next window,
before the arm module reads its output there — the same order of events as the C loop
(:mod:`objimp_jax.c_loop`), which runs tick by tick.

Object-board latency (this loop only). With ``Timing.object_lag = 1`` the object module's
output reaches the arm modules one arm window later than above: the arms of a window use
the output of the object ticks before it, not the one run at its start, so an output is
used 1.7–3.3 ms after its measurement (the paper's object board needs 2.2 ms to compute
one, which puts it at 2.2–3.8 ms; the window is the loop's grain).

Actuation latency (this loop only). The torques an arm tick computes are applied at once by
default. With a ``delay`` (physics steps) and a per-window ``jitter`` (physics steps), the
torques of a window's tick reach the motors only from step ``lag = clip(delay + jitter,
0, arm_every - 1)`` of that window; the previous torques are held before: a computation
and bus delay, and a tick instant that wanders from its nominal period.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax._pytree import pytree_dataclass
from objimp_jax.backends import mjx  # MJX (the mujoco-mjx package), imported quietly
from objimp_jax.controller import (
    PRIME_PASSES,
    Controller,
    ControllerState,
    Timing,
    arm_tick,
    init_controller_state,
    object_tick,
)
from objimp_jax.plant import Scene, Sensed, SensorNoise, actuator_order, add_noise, home_data, sense
from objimp_jax.records import Record, Rollout, diverged, record
from objimp_jax.solvers import apply_options
from objimp_jax.tasks import Task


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


@pytree_dataclass
class WindowCarry:
    """What one arm window hands the next (one world).

    Attributes:
      d: the MJX data at the window's first step.
      cs: the controller's state after the window's ticks.
      pending: the reading of an object tick captured inside the last window, or stale.
      pending_t: () s, the time of that reading.
      has_pending: () bool, whether the last window captured one.
    """

    d: Any
    cs: ControllerState
    pending: Sensed
    pending_t: Array
    has_pending: Array


@pytree_dataclass
class WindowInputs:
    """What the scan feeds each window (leading axis: the windows, priming passes first).

    Attributes:
      j: () int, the window's index (0 for the priming passes).
      offset: () int, the step within the window of an object capture, or -1.
      lag: () int, the step from which the window's torques apply (actuation latency).
      priming: () bool, a priming pass (:func:`objimp_jax.controller.prime`): no time passes.
    """

    j: Array
    offset: Array
    lag: Array
    priming: Array


def _select(flag: Array, a: Any, b: Any) -> Any:
    return jax.tree_util.tree_map(lambda x, y: jnp.where(flag, x, y), a, b)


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


@dataclasses.dataclass(frozen=True)
class _Loop:
    """One world's loop: what every stage of a window reads (the scene's layout, the timing,
    and the run's model, controller, task and noise)."""

    scene: Scene
    timing: Timing
    act: Array  # (k*6,) actuator ids, arm-major
    latency: bool  # torques apply from the window's lag, not at its tick
    mx: Any
    mx_quiet: Any  # mx with the sensors disabled
    ctrl: Controller
    task: Task
    noise: SensorNoise | None
    key: Array | None
    cs_init: ControllerState

    def read(self, d: Any, step: Array) -> tuple[Sensed, Sensed]:
        """The true reading of ``d``'s sensors and the controller's (noisy) one."""
        s = sense(self.scene, d.qpos, d.qvel, d.sensordata)
        return s, s if self.noise is None else add_noise(s, self.noise, jax.random.fold_in(self.key, step))

    def ticks(self, c: WindowCarry, x: WindowInputs, s_now: Sensed, t0: Array) -> ControllerState:
        """The window's controller ticks: the object module on the reading captured in the last
        window (or on this one where an object tick falls now), then every arm module."""
        # A priming pass (see prime) restarts the controller from its initial state.
        cs = _select(x.priming, self.cs_init, c.cs)
        s_obj = _select(c.has_pending, c.pending, s_now)
        t_obj = jnp.where(c.has_pending, c.pending_t, t0)
        cs_new = object_tick(self.ctrl, self.task, cs, s_obj, t_obj)
        run_obj = x.priming | c.has_pending | (x.offset == 0)
        out_before = cs.obj_out
        cs = _select(run_obj, cs_new, cs)
        if self.timing.object_lag:  # the arms act on the object output from before this window's tick
            late = _select(x.priming, cs.obj_out, out_before)
            return arm_tick(self.ctrl, cs.replace(obj_out=late), s_now).replace(obj_out=cs.obj_out)
        return arm_tick(self.ctrl, cs, s_now)

    def physics(
        self, d: Any, c: WindowCarry, x: WindowInputs, tau_new: Array, tau_old: Array, t0: Array
    ) -> tuple[Any, Sensed, Array]:
        """The window's physics steps with the torques held (from ``x.lag`` under latency):
        the data after them, and the reading (and time) of an object tick captured inside
        the window, else ``c``'s."""
        n_inner, dt, act = self.timing.arm_every, self.scene.dt, self.act

        def inner(c, i):
            d, pending, pend_t = c
            if self.latency:
                d = d.replace(ctrl=d.ctrl.at[act].set(jnp.where(i >= x.lag, tau_new, tau_old)))
            capture = (i == x.offset) & (x.offset > 0)
            _, s_i = self.read(d, x.j * n_inner + i)
            pending = _select(capture, s_i, pending)
            pend_t = jnp.where(capture, t0 + i * dt, pend_t)
            # The sensors are read at the start of the next window and at an object
            # capture: only the steps before those compute them. A priming pass is one
            # forward (no time passes) with its sensors.
            read_next = (i == n_inner - 1) | ((x.offset > 0) & (i == x.offset - 1)) | x.priming
            d = jax.lax.cond(
                x.priming & (i > 0),
                lambda d: d,
                lambda d: step(self.mx, self.mx_quiet, d, read_next, ~x.priming),
                d,
            )
            return (d, pending, pend_t), None

        return jax.lax.scan(inner, (d, c.pending, c.pending_t), jnp.arange(n_inner))[0]

    def window(self, c: WindowCarry, x: WindowInputs) -> tuple[WindowCarry, tuple[Record, Array]]:
        """One arm window: read, tick, record, hold the torques, step the physics."""
        d = c.d
        t0 = (x.j * self.timing.arm_every).astype(d.qpos.dtype) * self.scene.dt
        s_true, s_now = self.read(d, x.j * self.timing.arm_every)
        cs = self.ticks(c, x, s_now, t0)
        rec = record(self.scene, self.task, cs, s_true, d.site_xpos, d.site_xmat, t0)
        cs = _select(x.priming, self.cs_init.replace(obj_out=cs.obj_out, tau=cs.tau), cs)
        tau_new = cs.tau.reshape(-1).astype(d.ctrl.dtype)
        tau_old = d.ctrl[self.act]
        if not self.latency:
            d = d.replace(ctrl=d.ctrl.at[self.act].set(tau_new))
        d, pending, pend_t = self.physics(d, c, x, tau_new, tau_old, t0)
        bad = diverged(d.qpos, d.qvel, rec)
        return WindowCarry(d=d, cs=cs, pending=pending, pending_t=pend_t, has_pending=x.offset > 0), (rec, bad)


def _window_inputs(timing: Timing, n_windows: int, lags: Array) -> WindowInputs:
    """The scan's inputs: ``PRIME_PASSES`` priming passes, then the ``n_windows`` windows."""
    offsets = jnp.asarray(timing.object_capture_offsets(n_windows))
    n = PRIME_PASSES
    return WindowInputs(
        j=jnp.concatenate([jnp.zeros(n, jnp.int32), jnp.arange(n_windows, dtype=jnp.int32)]),
        offset=jnp.concatenate([jnp.full(n, -1, offsets.dtype), offsets]),
        lag=jnp.concatenate([jnp.zeros(n, lags.dtype), lags]),
        priming=jnp.arange(n + n_windows) < n,
    )


def make_mjx_rollout(scene: Scene, timing: Timing, n_windows: int) -> Callable[..., Rollout]:
    """A pure function ``(mx, d0, ctrl, task, noise=None, key=None, delay=None, jitter=None)
    -> Rollout`` of one world on MJX, ``n_windows`` arm windows of ``timing.arm_every`` steps.

    Wrap it in ``jax.vmap`` for a batch and ``jax.jit`` to compile. ``noise`` (with ``key``)
    corrupts what the controller reads; ``delay`` (() int, physics steps) and ``jitter``
    ((n_windows,) int, physics steps) delay the application of each arm tick's torques
    (module docstring); without either, torques apply at the tick.
    """
    if mjx is None:
        raise RuntimeError("mujoco-mjx is not installed")
    act = jnp.asarray(actuator_order(scene))
    n_inner = timing.arm_every

    def run(
        mx,
        d0,
        ctrl: Controller,
        task: Task,
        noise: SensorNoise | None = None,
        key: Array | None = None,
        delay: Array | None = None,
        jitter: Array | None = None,
    ) -> Rollout:
        latency = delay is not None or jitter is not None
        if latency:
            delay = jnp.zeros((), jnp.int32) if delay is None else jnp.asarray(delay, jnp.int32)
            jitter = jnp.zeros(n_windows, jnp.int32) if jitter is None else jnp.asarray(jitter, jnp.int32)
            lags = jnp.clip(delay + jitter, 0, n_inner - 1)
        else:
            lags = jnp.zeros(n_windows, jnp.int32)
        loop = _Loop(
            scene=scene, timing=timing, act=act, latency=latency, mx=mx,
            mx_quiet=apply_options(mx, {"disable": ["sensor"]}),  # the same model, sensors skipped
            ctrl=ctrl, task=task, noise=noise, key=key, cs_init=init_controller_state(ctrl, task),
        )  # fmt: skip
        # The priming passes run as the scan's first windows, through the same code as the
        # others (one copy of the physics and the law in the program: half its size).
        # The carry takes the dtypes mjx.forward gives (some index fields widen).
        like = jax.eval_shape(mjx.forward, mx, d0)
        d0 = jax.tree_util.tree_map(lambda x, t: jnp.asarray(x, t.dtype), d0, like)
        carry = WindowCarry(
            d=d0, cs=loop.cs_init, pending=loop.read(d0, 0)[1], pending_t=jnp.zeros((), d0.qpos.dtype),
            has_pending=jnp.zeros((), bool),
        )  # fmt: skip
        # Seeded: the scan's batching and tangent rules then trace its body once.
        carry = _seeded(carry, (mx, d0, ctrl, task, noise, key, delay, jitter))
        last, (recs, bad) = jax.lax.scan(loop.window, carry, _window_inputs(timing, n_windows, lags))
        n = PRIME_PASSES
        recs = jax.tree_util.tree_map(lambda x: x[n:], recs)
        cs = last.cs
        return Rollout(records=recs, diverged=jnp.any(bad[n:]), near_singular=cs.near_singular, saturated=cs.saturated)

    return run


def mjx_home(scene: Scene, dtype: Any = jnp.float32):
    """``(mx, d0)``: the MJX model and the home state, in ``dtype``."""
    mx = mjx.put_model(scene.model)
    d0 = mjx.put_data(scene.model, home_data(scene))
    # astype keeps the model's numpy fields numpy (MJX indexes with them at trace time)
    cast = lambda t: jax.tree_util.tree_map(  # noqa: E731
        lambda x: x.astype(dtype) if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) else x, t
    )
    return cast(mx), cast(d0)
