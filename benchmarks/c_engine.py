"""The closed loop on the MuJoCo C engine (``c_engine``): ``mujoco.batch.Batch`` stepping the
worlds between controller ticks on one thread and on all host threads, the law batched in JAX on
the CPU, and the library's reference loop ``c_loop.run_c``."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

import jax
import mujoco
import mujoco.batch
import numpy as np

from objimp_jax import c_loop, controller, records
from objimp_jax.backends import cpu_model
from objimp_jax.bench.common import Setup, log, median, now, scaled, tree_to, world_scales
from objimp_jax.plant import actuator_order, sense

_LAW_FNS: dict[int, tuple[Callable, Callable]] = {}


def _law_fns(setup: Setup) -> tuple[Callable, Callable]:
    """The jitted, batched priming and tick of the C-engine loop, shared by every loop of
    one setup (so loops of the same size compile once)."""
    key = id(setup)
    if key in _LAW_FNS:
        return _LAW_FNS[key]
    sc = setup.scene
    sense_b = jax.vmap(lambda qp, qv, sd: sense(sc, qp, qv, sd))

    def prime(ctrl, task, s, qp, qv, sd):
        ctrls = jax.vmap(scaled, (None, 0))(ctrl, s)
        return jax.vmap(controller.prime, (0, None, 0))(ctrls, task, sense_b(qp, qv, sd))

    def tick(ctrl, task, s, cs, qp, qv, sd, t, obj, arm):
        # obj and arm are the same for every world: lax.cond runs only the modules that tick.
        sens = sense_b(qp, qv, sd)
        ctrls = jax.vmap(scaled, (None, 0))(ctrl, s)
        obj_b = jax.vmap(controller.object_tick, (0, None, 0, 0, None))
        cs = jax.lax.cond(obj, lambda c: obj_b(ctrls, task, c, sens, t), lambda c: c, cs)
        cs = jax.lax.cond(arm, lambda c: jax.vmap(controller.arm_tick)(ctrls, c, sens), lambda c: c, cs)
        return cs, cs.tau.reshape(qp.shape[0], -1)

    _LAW_FNS[key] = (jax.jit(prime), jax.jit(tick))
    return _LAW_FNS[key]


class CBatchLoop:
    """The closed loop of ``nsim`` worlds on the C engine (``mujoco.batch.Batch``, ``nthread``
    threads), the law evaluated for all worlds at once, jitted on the CPU.

    The order of events is that of ``c_loop.run_c``: at every step where a module ticks the
    sensors are read (MuJoCo's sensors lag the state by one step), the object module runs
    before the arm module, and the torques are held until the next arm tick.
    """

    def __init__(self, setup: Setup, nsim: int, nthread: int, cpu: Any):
        self.setup, self.nsim, self.cpu = setup, nsim, cpu
        sc = setup.scene
        self.model = sc.model
        self.batch = mujoco.batch.Batch(self.model, nsim, nthread)
        self.nthread = int(self.batch.nthread)
        self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self.ctrl_v, self.sensordata = self.batch.bind("ctrl"), self.batch.bind("sensordata")
        self.act = actuator_order(sc)
        self.host_dtype = np.dtype(setup.dtype)
        self.ctrl = tree_to(setup.ctrl, cpu)
        self.task = tree_to(setup.task, cpu)
        self.scales = jax.device_put(world_scales(nsim, setup.dtype), cpu)
        self._prime, self._tick = _law_fns(setup)

    def _read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = self.host_dtype
        return (np.array(self.qpos, f), np.array(self.qvel, f), np.array(self.sensordata, f))

    def reset(self) -> Any:
        """Home state, controller primed as in ``c_loop.run_c``; returns the controller state."""
        b, sc = self.batch, self.setup.scene
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[:] = sc.home_qpos
        self.qvel[:] = sc.home_qvel
        self.ctrl_v[:] = 0.0
        b.forward()
        cs = None
        for _ in range(controller.PRIME_PASSES):
            cs = self._prime(self.ctrl, self.task, self.scales, *self._read())
            self.ctrl_v[:, self.act] = np.asarray(cs.tau).reshape(self.nsim, -1)
            b.forward()
        return cs

    def events(self, n_steps: int) -> list[tuple[int, int, bool, bool]]:
        """(step, steps to the next event, object tick, arm tick) for every tick step."""
        tm = self.setup.timing
        ev = sorted(set(range(0, n_steps, tm.object_every)) | set(range(0, n_steps, tm.arm_every)))
        nxt = [*ev[1:], n_steps]
        return [(s, n - s, s % tm.object_every == 0, s % tm.arm_every == 0) for s, n in zip(ev, nxt, strict=True)]

    def run(self, n_steps: int, trace_world: int | None = None) -> dict[str, Any]:
        """One closed-loop run from home; times the physics and the law apart."""
        # The law runs on the CPU whatever the default device (the cache of a jitted
        # function is keyed on it, so every call is made under the same one).
        with jax.default_device(self.cpu):
            return self._run(n_steps, trace_world)

    def _run(self, n_steps: int, trace_world: int | None) -> dict[str, Any]:
        cs = self.reset()
        dt, hd = self.setup.scene.dt, self.host_dtype
        a = self.setup.scene.obj_qpos_adr
        t_phys = t_law = 0.0
        trace = []
        for step, gap, obj, arm in self.events(n_steps):
            t0 = now()
            t = np.asarray(step * dt, hd)
            cs, tau = self._tick(self.ctrl, self.task, self.scales, cs, *self._read(), t, np.bool_(obj), np.bool_(arm))
            if arm:
                self.ctrl_v[:, self.act] = np.asarray(tau)
                if trace_world is not None:
                    trace.append(np.array(self.qpos[trace_world, a : a + 3]))
            t1 = now()
            self.batch.step(nstep=gap)
            t2 = now()
            t_law += t1 - t0
            t_phys += t2 - t1
        return {"law_s": t_law, "physics_s": t_phys, "total_s": t_law + t_phys, "trace": trace}

    def warm(self) -> None:
        """Compile every tick variant: a run through steps 0 (both modules), ``arm_every``
        (arm alone) and ``object_every`` (object alone)."""
        self.run(max(self.setup.timing.object_every, self.setup.timing.arm_every) + 1)


def bench_c_batch(loop: CBatchLoop, n_windows: int, repeats: int) -> dict[str, Any]:
    """Closed-loop rate of a warmed C-engine batch loop (median of ``repeats`` runs)."""
    setup, nsim = loop.setup, loop.nsim
    n_steps = n_windows * setup.timing.arm_every
    runs = [loop.run(n_steps) for _ in range(repeats)]
    total = median([r["total_s"] for r in runs])
    law = median([r["law_s"] for r in runs])
    phys = median([r["physics_s"] for r in runs])
    return {
        "nsim": nsim,
        "nthread": loop.nthread,
        "physics_steps": n_steps,
        "env_steps_per_s": nsim * n_steps / total,
        "run_s": total,
        "runs_s": [r["total_s"] for r in runs],
        "physics_s": phys,
        "law_s": law,
        "physics_only_env_steps_per_s": nsim * n_steps / phys,
        "law_share": law / total,
    }


def check_against_run_c(loop: CBatchLoop, ref: records.Rollout) -> dict[str, Any]:
    """World 0 of the batched C loop (the paper's gains) against ``c_loop.run_c``: the
    object's position at every arm tick."""
    p_ref = np.asarray(ref.records.obj_pos)
    n_steps = p_ref.shape[0] * loop.setup.timing.arm_every
    trace = np.stack(loop.run(n_steps, trace_world=0)["trace"])
    return {"windows": int(p_ref.shape[0]), "max_abs_obj_pos_diff_m": float(np.abs(trace - p_ref).max())}


class CEngineBench:
    """The closed loop on the C engine: batch loops on all threads and on one, and the
    library's ``c_loop.run_c``. ``prepare`` compiles (and may overlap other compilations);
    ``measure`` times."""

    def __init__(self, setup: Setup, cfg: dict[str, Any], cpu: Any):
        self.setup, self.cfg, self.cpu = setup, cfg, cpu

    def prepare(self) -> None:
        setup, cfg, cpu = self.setup, self.cfg, self.cpu
        t = now()
        self.loop_all = CBatchLoop(setup, cfg["c_nsim"], 0, cpu)
        self.loop_all.warm()
        self.loop_one = CBatchLoop(setup, cfg["c_single_nsim"], 1, cpu)
        self.loop_one.warm()
        with jax.default_device(cpu):
            self.ctrl, self.task = tree_to(setup.ctrl, cpu), tree_to(setup.task, cpu)
            # run_c's first call compiles its module-level jits; its records are the reference
            # of the check.
            self.ref = c_loop.run_c(setup.scene, self.ctrl, self.task, setup.timing, cfg["check_windows"])
        self.prepare_s = now() - t

    def _run_c_rate(self) -> dict[str, Any]:
        """Marginal cost per step of ``c_loop.run_c`` (one world, JAX calls at each tick): the
        difference of two horizons cancels its set-up (jitting its helpers at each call)."""
        windows = self.cfg["run_c_windows"]
        if not windows:
            return {"windows": None, "run_s": None, "env_steps_per_s": None}
        ts = []
        with jax.default_device(self.cpu):
            for nw in windows:
                best = math.inf
                for _ in range(2):  # its set-up (jitting two helpers) varies: the best of two
                    t = now()
                    c_loop.run_c(self.setup.scene, self.ctrl, self.task, self.setup.timing, nw)
                    best = min(best, now() - t)
                ts.append(best)
        d_steps = (windows[1] - windows[0]) * self.setup.timing.arm_every
        rate = d_steps / (ts[1] - ts[0]) if ts[1] > ts[0] else None
        return {"windows": list(windows), "run_s": ts, "env_steps_per_s": rate}

    def measure(self) -> dict[str, Any]:
        cfg = self.cfg
        out: dict[str, Any] = {
            "host_cpu": cpu_model(),
            "host_threads": os.cpu_count(),
            "solver": "the scene's (C engine)",
            "prepare_s": self.prepare_s,
        }
        out["all_threads"] = bench_c_batch(self.loop_all, cfg["c_windows"], cfg["repeats"])
        a = out["all_threads"]
        log(f"  C engine, {a['nthread']} threads, {a['nsim']} worlds: {a['env_steps_per_s']:.4g} env-steps/s")
        out["one_thread"] = bench_c_batch(self.loop_one, cfg["c_windows"], cfg["repeats"])
        o = out["one_thread"]
        log(f"  C engine, 1 thread, {o['nsim']} worlds: {o['env_steps_per_s']:.4g} env-steps/s")
        out["run_c"] = self._run_c_rate()
        if out["run_c"]["env_steps_per_s"]:
            log(f"  c_loop.run_c: {out['run_c']['env_steps_per_s']:.4g} env-steps/s")
        out["check_against_run_c"] = check_against_run_c(self.loop_one, self.ref)
        return out
