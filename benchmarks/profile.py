"""The profile of a closed-loop step (``profile``): at one batch, the physics alone (speed and
default solver settings, four line-search steps, without sensors) and the law alone, to say which
part of a step takes the time."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import controller, mjx_loop, records
from objimp_jax.backends import mjx
from objimp_jax.bench.common import Setup, log, median, scaled, time_runs, world_scales
from objimp_jax.bench.mjx import Compiler
from objimp_jax.plant import actuator_order, sense
from objimp_jax.solvers import apply_options, solver_settings


def _held_data(setup: Setup) -> Any:
    """MJX home data with the primed controller's holding torques in ``ctrl``."""
    s = sense(setup.scene, setup.d0.qpos, setup.d0.qvel, setup.d0.sensordata)
    cs = jax.jit(controller.prime)(setup.ctrl, setup.task, s)
    act = jnp.asarray(actuator_order(setup.scene))
    return setup.d0.replace(ctrl=setup.d0.ctrl.at[act].set(cs.tau.reshape(-1).astype(setup.d0.ctrl.dtype))), cs, s


def physics_program(setup: Setup, n_steps: int) -> Callable:
    """``(mx, d_held, scales) -> ()``: ``n_steps`` of ``mjx.step`` per world with the holding
    torques held constant, no law, sensors computed at every step; vmapped over ``scales``."""

    def one(mx, d, s):
        d = d.replace(qvel=d.qvel * s)  # a per-world input, so the batch is real

        def body(d, _):
            return mjx.step(mx, d), None

        d = jax.lax.scan(body, d, None, length=n_steps)[0]
        # The sensors are an output: otherwise XLA drops their (unread) computation from the
        # loop, while the closed loop reads them at every step.
        return d.qpos[setup.scene.obj_qpos_adr + 2] + jnp.sum(d.sensordata)

    return jax.vmap(one, in_axes=(None, None, 0))


def law_program(setup: Setup, n_windows: int) -> Callable:
    """The law alone, as the MJX loop runs it once per arm window (object module, arm
    modules, record), vmapped over worlds: ``(ctrl, task, cs, s, site_xpos, site_xmat,
    scales) -> ()`` per world."""
    scene = setup.scene
    k = scene.k
    dq = jnp.asarray(1e-6 * np.sin(np.arange(n_windows * k * 6)).reshape(n_windows, k, 6), setup.dtype)
    ts = jnp.asarray(np.arange(n_windows) * setup.timing.arm_every * scene.dt, setup.dtype)

    def one(ctrl, task, cs, s, site_xpos, site_xmat, scale):
        ctrl = scaled(ctrl, scale)

        def body(c, x):
            e, t = x
            si = s.replace(q=s.q + e)
            c = controller.object_tick(ctrl, task, c, si, t)
            c = controller.arm_tick(ctrl, c, si)
            rec = records.record(scene, task, c, si, site_xpos, site_xmat, t)
            return c, rec.weld_gap + rec.obj_pos[2]

        c, ys = jax.lax.scan(body, cs, (dq, ts))
        return jnp.sum(c.tau) + jnp.sum(ys)

    return jax.vmap(one, in_axes=(None, None, None, None, None, None, 0))


class ProfileBench:
    """At one batch: the physics alone (speed and default solver, and without sensors) and
    the law alone, to say which part of a closed-loop step takes the time."""

    def __init__(self, setup: Setup, compiler: Compiler, batch: int, n_steps: int):
        self.setup, self.batch, self.n_steps = setup, batch, n_steps
        d_held, cs0, s0 = _held_data(setup)
        scales = world_scales(batch, setup.dtype)
        default_mx = mjx_loop.mjx_home(setup.scene, setup.dtype)[0]
        variants = {
            "physics_speed_solver": setup.mx,
            "physics_default_solver": default_mx,
            "physics_four_linesearch_steps": apply_options(default_mx, {"iterations": 1, "ls_iterations": 4}),
            "physics_no_sensors": apply_options(setup.mx, {"disable": ["sensor"]}),
        }
        phys = physics_program(setup, n_steps)
        self.progs = {
            k: compiler.add(f"profile {k} batch {batch}", phys, (mx, d_held, scales), batch=batch)
            for k, mx in variants.items()
        }
        self.n_windows = max(1, n_steps // setup.timing.arm_every)
        law_args = (setup.ctrl, setup.task, cs0, s0, d_held.site_xpos, d_held.site_xmat, scales)
        self.progs["law"] = compiler.add(f"profile law batch {batch}", law_program(setup, self.n_windows), law_args)

    def measure(self, repeats: int, closed_loop_rate: float | None) -> dict[str, Any]:
        out: dict[str, Any] = {"batch": self.batch, "physics_steps": self.n_steps}
        for k, p in self.progs.items():
            runs, _ = time_runs(p.compiled, p.args, repeats)
            run_s = median(runs)
            r = {"run_s": run_s, "lower_s": p.lower_s, "compile_s": p.compile_s}
            if k == "law":
                r["windows"] = self.n_windows
                r["per_window_s"] = run_s / self.n_windows
                r["per_env_step_equivalent_s"] = run_s / (self.n_windows * self.setup.timing.arm_every * self.batch)
                log(f"  law alone: {r['per_window_s'] * 1e3:.3f} ms per window of {self.batch} worlds")
            else:
                r["solver"] = solver_settings(p.args[0])
                r["env_steps_per_s"] = self.batch * self.n_steps / run_s
                log(f"  {k}: {r['env_steps_per_s']:.4g} env-steps/s")
            out[k] = r
            p.compiled = None
        phys = 1.0 / out["physics_speed_solver"]["env_steps_per_s"]
        sensors = phys - 1.0 / out["physics_no_sensors"]["env_steps_per_s"]
        law = out["law"]["per_env_step_equivalent_s"]
        parts: dict[str, Any] = {
            "physics_s_per_env_step": phys,
            "of_which_sensors_s": sensors,
            "law_s_per_env_step": law,
        }
        if closed_loop_rate:
            total = 1.0 / closed_loop_rate
            parts["closed_loop_s_per_env_step"] = total
            parts["physics_share"] = phys / total
            parts["sensor_share"] = sensors / total
            parts["law_share"] = law / total
            parts["rest_share"] = 1.0 - (phys + law) / total
        out["breakdown"] = parts
        return out
