"""The closed loop on the MuJoCo C engine (``mujoco.mj_step``), one world: the reference
for the MJX loop, running the same jitted controller tick by tick."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import Array

from objimp_jax import xla_options
from objimp_jax.controller import PRIME_PASSES, Controller, Timing, arm_tick, init_controller_state, object_tick
from objimp_jax.plant import Scene, SensorNoise, actuator_order, add_noise, home_data, sense
from objimp_jax.records import Rollout, diverged, record
from objimp_jax.tasks import Task

# The C loop's controller steps, jitted once at module level: each compiles once per
# scene (a static argument, hashed by its content), argument structure and dtype, not again
# on every call of run_c.
_c_sense = jax.jit(sense, static_argnums=0)
_c_record = jax.jit(record, static_argnums=0)


_c_noise = jax.jit(add_noise)
_c_init = jax.jit(init_controller_state)
# The controller's steps, (object_tick, arm_tick): with XLA's options for DH arm models, and
# with those an MJCF arm model needs (xla_options.jit). The priming passes
# (controller.prime) run through the same two programs: no third one to compile.
_STEP_FNS = (object_tick, arm_tick)
_C_STEPS = {False: tuple(jax.jit(f) for f in _STEP_FNS), True: tuple(xla_options.jit(f) for f in _STEP_FNS)}


def run_c(
    scene: Scene,
    ctrl: Controller,
    task: Task,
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
    _c_object_tick, _c_arm_tick = _C_STEPS[xla_options.holds_mjcf_arm(ctrl)]

    def sense_j(qp, qv, sd, step=0):
        s = _c_sense(scene, qp, qv, sd)
        return (s, s) if noise is None else (s, _c_noise(s, noise, jax.random.fold_in(key, step)))

    dtype = ctrl.g_world.dtype
    # Every tick's input committed to the default device from the start, as the ticks'
    # outputs are: a program of MJCF arm models called on both compiles twice.
    dev = jax.devices()[0]
    ctrl, task, cs0, t0 = jax.device_put((ctrl, task, _c_init(ctrl, task), jnp.zeros((), dtype)), dev)
    for _ in range(PRIME_PASSES):  # controller.prime, tick by tick
        s0 = sense_j(*(jnp.asarray(x, dtype) for x in (d.qpos, d.qvel, d.sensordata)))[1]
        held = _c_arm_tick(ctrl, _c_object_tick(ctrl, task, cs0, s0, t0), s0)
        cs = cs0.replace(obj_out=held.obj_out, tau=held.tau)
        d.ctrl[act] = np.asarray(cs.tau).reshape(-1)
        mujoco.mj_forward(m, d)
    recs, bad = [], False
    for step in range(n_windows * timing.arm_every):
        obj_tick, arm_tick_now = step % timing.object_every == 0, step % timing.arm_every == 0
        if obj_tick or arm_tick_now:
            t = jax.device_put(np.asarray(step * scene.dt, dtype), dev)
            s_true, s = sense_j(*(jnp.asarray(x, dtype) for x in (d.qpos, d.qvel, d.sensordata)), step)
            if obj_tick:
                cs = _c_object_tick(ctrl, task, cs, s, t)
            if arm_tick_now:
                cs = _c_arm_tick(ctrl, cs, s)
                r = _c_record(
                    scene, task, cs, s_true, jnp.asarray(d.site_xpos, dtype), jnp.asarray(d.site_xmat, dtype), t
                )
                recs.append(r)
                bad = bad or bool(diverged(jnp.asarray(d.qpos), jnp.asarray(d.qvel), r))
                d.ctrl[act] = np.asarray(cs.tau).reshape(-1)
        mujoco.mj_step(m, d)
    # Stacked on the host: a device stack of T arrays would compile once per horizon.
    stacked = jax.tree_util.tree_map(lambda *x: jnp.asarray(np.stack([np.asarray(v) for v in x])), *recs)
    return Rollout(records=stacked, diverged=jnp.asarray(bad), near_singular=cs.near_singular, saturated=cs.saturated)
