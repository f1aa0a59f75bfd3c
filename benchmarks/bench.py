"""Closed-loop throughput of the object-impedance law around MJX, against the MuJoCo C engine.

Everything runs the figure-4 experiment (scene ``dual_bar``: two PUMA 560 arms holding a
bar, the paper's gains and descent) with the **full law in the loop**: the object module
every 22 physics steps, the arm modules every 17, physics at 0.1 ms. One env-step is one
physics step of one world.

Sections (each one a key of the JSON document):

* ``per_batch``: batched MJX rollouts, ``jax.vmap`` over worlds (each world with its own
  stiffness and damping, scaled by 0.9 ... 1.1) under one ``jax.jit``. Tracing
  (``lower``) and XLA compilation (``compile``) are timed apart from the runs; each run ends
  in ``jax.block_until_ready``; the median of ``repeats`` runs after one warm-up run.
  ``env_steps_per_s = batch * physics steps / run time``. Each world returns its figure-4
  metrics (peak position error, peak internal force) and its divergence flag, as a gain
  sweep would; the controller's priming before t = 0 is not counted as steps.
* ``c_engine``: the same closed loop on the MuJoCo C engine, ``mujoco.batch.Batch`` stepping
  the worlds between controller ticks on one thread and on all host threads, the law
  evaluated for all worlds at once by the same JAX code, jitted on the CPU; and the
  library's reference loop ``rollout.run_c`` (one world, JAX calls at every tick), as its
  marginal cost per step.
* ``controller_tick``: one world's object module and arm module on the CPU, per call of the
  jitted function (dispatch included) and inside a ``lax.scan`` of many ticks (compute
  alone), beside the paper's periods of 2.2 ms and 1.7 ms.
* ``memory``: XLA's account of each batched program (arguments, outputs, temporaries), per
  world; the device's memory limit and peak use; the largest batch that fits.
* ``gradient``: the value and gradient of a tuning objective (mean squared position error
  and internal force, over the paper's bounds) with respect to the log-scales of four gains,
  through a short batched rollout: forward mode (``jax.jvp``, one tangent per gain) and,
  where asked, reverse mode (``jax.value_and_grad``).
* ``profile``: at one batch, the physics alone (torques held constant, no law, sensors
  computed) with the speed settings, MJX's default solver and four line-search steps, the
  physics without sensors, and the law alone, to say which part of a closed-loop step
  takes the time.
* ``fig4``: the whole figure-4 run at the bench's settings on this device, with its metrics.

``solver_check`` (``--solver-check``) instead compares the figure-4 metrics of MJX's default
solver with those of the speed settings (and of a control: the default solver with the
gains changed by one part in a million), in float64 and float32.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import datetime
import json
import math
import os
import pathlib
import platform
import statistics
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import mujoco.batch
import numpy as np
from mujoco import mjx

from experiments import paper, reproduce
from objimp_jax import metrics, rollout
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import actuator_order, load_scene, sense

EXPERIMENT = "fig4"
# Solver settings used for speed, chosen on evidence (BENCHMARKS.md, ``--solver-check``): the
# welds are the only active constraints of figure 4, so the constraint cost is quadratic and
# Newton's first step, with the line search's first point, is exact.
SPEED_SOLVER: dict[str, Any] = {"iterations": 1, "ls_iterations": 1}
# What ``--solver-check`` compares with MJX's defaults.
CHECK_VARIANTS: dict[str, dict[str, Any]] = {
    "speed": SPEED_SOLVER,
    "four_linesearch_steps": {"iterations": 1, "ls_iterations": 4},
    # Control: MJX's default solver with the gains changed by one part in a million, to
    # show how much the metrics move for reasons that are not the solver.
    "control_gains_1e-6": {"kp_scale": 1.0 + 1e-6},
}
GAIN_SPREAD = 0.1  # each world's kp and kv are scaled by a factor in [1 - spread, 1 + spread]
GRAD_GAINS = ("kp", "kv", "int_kp", "int_ki")
PAPER_OBJECT_PERIOD_S = 2.2e-3
PAPER_ARM_PERIOD_S = 1.7e-3

# Defaults of a full run and of --quick.
FULL = dict(
    batches=(16384, 1, 256, 4096, 65536, 262144),
    steps=1020,
    env_steps_per_run=1.5e7,
    min_windows=6,
    repeats=3,
    c_nsim=4096,
    c_single_nsim=64,
    c_windows=30,
    run_c_windows=(5, 125),
    check_windows=3,
    tick_calls=300,
    tick_scan=2000,
    grad_batch=256,
    grad_windows=20,
    rev_batch=256,
    profile_batch=65536,
    scaling_per_device=65536,
)
QUICK = dict(
    batches=(8,),
    steps=34,
    env_steps_per_run=None,
    min_windows=1,
    repeats=3,
    c_nsim=4,
    c_single_nsim=4,
    c_windows=2,
    run_c_windows=None,
    check_windows=2,
    tick_calls=50,
    tick_scan=100,
    grad_batch=1,
    grad_windows=2,
    rev_batch=1,
    scaling_per_device=2,
)
SECTIONS = (
    "mjx", "c_engine", "controller_tick", "memory", "gradient", "gradient_reverse", "profile", "fig4", "scaling",
)  # fmt: skip
QUICK_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory")
CPU_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory", "gradient")
GPU_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory", "gradient", "profile", "fig4", "scaling")


# --------------------------------------------------------------------------------------
# Setup


@dataclasses.dataclass(frozen=True)
class Setup:
    """The figure-4 closed loop, ready to run: scene, controller, task and MJX model/data."""

    exp: paper.Experiment
    scene: Any
    timing: rollout.Timing
    ctrl: rollout.Controller
    task: Any
    mx: Any
    d0: Any
    dtype: Any
    solver: dict[str, Any]


def apply_solver(mx: Any, solver: dict[str, Any] | None) -> Any:
    """``mx`` with solver options replaced: ``iterations``, ``ls_iterations``, ``tolerance``,
    and ``disable`` (names of ``mjx.DisableBit`` flags to set)."""
    if not solver:
        return mx
    opts = {k: v for k, v in solver.items() if k != "disable"}
    flags = mx.opt.disableflags
    for name in solver.get("disable", ()):
        flags = flags | getattr(mjx.DisableBit, name.upper())
    return mx.replace(opt=mx.opt.replace(disableflags=flags, **opts))


def solver_settings(mx: Any) -> dict[str, Any]:
    """The solver settings of an MJX model, as plain values."""
    o = mx.opt
    flags = [f.name.lower() for f in mjx.DisableBit if f and (int(o.disableflags) & int(f)) == int(f)]
    return {
        "solver": mjx.SolverType(o.solver).name,
        "iterations": int(o.iterations),
        "ls_iterations": int(o.ls_iterations),
        "tolerance": float(o.tolerance),
        "ls_tolerance": float(o.ls_tolerance),
        "integrator": mjx.IntegratorType(o.integrator).name,
        "cone": mjx.ConeType(o.cone).name,
        "disabled": flags,
    }


def make_setup(dtype: Any = jnp.float32, solver: dict[str, Any] | None = None, name: str = EXPERIMENT) -> Setup:
    exp = paper.get(name)
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    timing = paper.timing_for(exp)
    ctrl = rollout.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
    task = paper.build_task(exp, scene, dtype)
    mx, d0 = rollout.mjx_home(scene, dtype)
    mx = apply_solver(mx, solver)
    return Setup(exp, scene, timing, ctrl, task, mx, d0, dtype, dict(solver or {}))


def world_scales(batch: int, dtype: Any) -> jax.Array:
    """(batch,) gain factors in [1 - GAIN_SPREAD, 1 + GAIN_SPREAD]; world 0 has the paper's gains."""
    return jnp.asarray(1.0 + GAIN_SPREAD * np.sin(np.arange(batch)), dtype)


def scaled(ctrl: rollout.Controller, s: jax.Array) -> rollout.Controller:
    """The controller with its target stiffness and damping scaled by ``s``."""
    g = ctrl.gains
    return ctrl.replace(gains=g.replace(kp=g.kp * s, kv=g.kv * s))


def windows_for(batch: int, steps: int, arm_every: int, env_steps_per_run: float | None, min_windows: int) -> int:
    """Arm windows per run: ``steps`` physics steps, fewer for large batches so that one run
    stays near ``env_steps_per_run`` env-steps."""
    n = max(1, math.ceil(steps / arm_every))
    if env_steps_per_run:
        n = min(n, max(min_windows, round(env_steps_per_run / (batch * arm_every))))
    return n


# --------------------------------------------------------------------------------------
# Small tools


def _now() -> float:
    return time.perf_counter()


def _median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


def _memory_analysis(compiled: Any) -> dict[str, int] | None:
    try:
        ma = compiled.memory_analysis()
    except Exception:  # not every backend reports it
        return None
    if ma is None:
        return None
    return {
        "argument_bytes": int(ma.argument_size_in_bytes),
        "output_bytes": int(ma.output_size_in_bytes),
        "temp_bytes": int(ma.temp_size_in_bytes),
        "alias_bytes": int(ma.alias_size_in_bytes),
    }


def _time_runs(compiled: Callable, args: Sequence[Any], repeats: int, warmup: int = 1) -> tuple[list[float], Any]:
    out = None
    for _ in range(warmup):
        out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t = _now()
        out = jax.block_until_ready(compiled(*args))
        runs.append(_now() - t)
    return runs, out


def cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(dev: Any) -> str:
    """The card's name as the driver reports it (the CPU's model on the CPU)."""
    return cpu_model() if dev.platform == "cpu" else str(dev.device_kind)


def versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "objimp-jax"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    for plugin in ("jax-cuda13-plugin", "jax-cuda12-plugin"):
        try:
            out[plugin] = metadata.version(plugin)
        except metadata.PackageNotFoundError:
            pass
    return out


def _log(msg: str) -> None:
    print(msg, flush=True)


# --------------------------------------------------------------------------------------
# MJX: batched closed-loop rollouts


def world_summary(out: rollout.Rollout) -> dict[str, jax.Array]:
    """What each world of a sweep returns: its figure-4 metrics and divergence flag."""
    m = metrics.free_motion_metrics(out.records)
    return {"pos_err_max_m": m["pos_err_max_m"], "int_force_max_N": m["int_force_max_N"], "diverged": out.diverged}


def batched_rollout(setup: Setup, n_windows: int) -> Callable:
    """``(mx, d0, ctrl, task, scales) -> per-world summaries``, vmapped over ``scales``."""
    run = rollout.make_mjx_rollout(setup.scene, setup.timing, n_windows)

    def one(mx, d0, ctrl, task, s):
        return world_summary(run(mx, d0, scaled(ctrl, s), task))

    return jax.vmap(one, in_axes=(None, None, None, None, 0))


@dataclasses.dataclass
class _Program:
    """A traced program on its way to be compiled and run."""

    name: str
    args: tuple
    batch: int = 1
    n_windows: int = 0
    lowered: Any = None
    lower_s: float = 0.0
    compiled: Any = None
    compile_s: float = 0.0
    alone: bool = False
    future: Any = None
    n_devices: int = 1


# Compiler options of the MJX programs; --quick trades run speed for compile time, since an
# MJX rollout compiles for minutes on a small CPU.
QUICK_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
_COMPILER_OPTIONS: dict[str, Any] = {}


def _compile_timed(lowered: Any) -> tuple[Any, float]:
    t = _now()
    c = lowered.compile(compiler_options=dict(_COMPILER_OPTIONS)) if _COMPILER_OPTIONS else lowered.compile()
    return c, _now() - t


class Compiler:
    """Traces on the caller's thread, compiles on ``workers`` threads.

    With ``first_alone``, the first program compiles with no other compilation beside it
    (only the tracing of the next programs): its time is the honest compile time. The
    others wait for it, then compile side by side. ``wait`` returns once all are compiled,
    so that no compilation overlaps a timed run.
    """

    def __init__(self, workers: int, first_alone: bool = True):
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, workers))
        self.first_alone = first_alone
        self.first: Any = None
        self.queue: list[_Program] = []
        self.lock = threading.Lock()
        self.programs: list[_Program] = []
        self.errors: dict[str, str] = {}

    def add(self, name: str, fn: Callable, args: tuple, **fields: Any) -> _Program:
        p = _Program(name=name, args=args, **fields)
        t = _now()
        p.lowered = jax.jit(fn).lower(*args)
        p.lower_s = _now() - t
        self.programs.append(p)
        with self.lock:
            if self.first is None and self.first_alone:
                p.alone = True
                p.future = self.first = self.pool.submit(_compile_timed, p.lowered)
                self.first.add_done_callback(lambda _: self._flush())
            elif self.first is not None and not self.first.done():
                self.queue.append(p)
            else:
                p.future = self.pool.submit(_compile_timed, p.lowered)
        _log(f"  {name}: traced in {p.lower_s:.1f} s")
        return p

    def _flush(self) -> None:
        with self.lock:
            for p in self.queue:
                p.future = self.pool.submit(_compile_timed, p.lowered)
            self.queue = []

    def wait(self, deadline: float | None = None) -> list[str]:
        """Wait for every compilation, or until ``deadline`` (a ``time.perf_counter()``);
        returns the names of the programs still compiling then."""

        def left() -> float | None:
            return None if deadline is None else max(0.0, deadline - _now())

        late = []
        if self.first is not None:
            concurrent.futures.wait([self.first], timeout=left())
            if self.first.done():
                self._flush()
        for p in self.programs:
            if p.compiled is not None:
                continue
            if p.future is None:  # still queued behind the first
                late.append(p.name)
                continue
            try:
                p.compiled, p.compile_s = p.future.result(timeout=left())
            except concurrent.futures.TimeoutError:
                late.append(p.name)
                continue
            except Exception as e:  # a program that does not compile is reported, not fatal
                self.errors[p.name] = f"{type(e).__name__}: {str(e)[:800]}"
                _log(f"  {p.name}: compilation failed: {self.errors[p.name][:300]}")
                continue
            p.lowered = None
            _log(f"  {p.name}: compiled in {p.compile_s:.1f} s{' (alone)' if p.alone else ''}")
        self.pool.shutdown(wait=not late, cancel_futures=True)
        self.late = late
        return late


class MjxBench:
    """Throughput of batched MJX rollouts at each batch size: ``prepare`` traces and hands the
    programs to the compiler; ``measure`` runs them (median of ``repeats`` after a warm-up)."""

    def __init__(self, setup: Setup, compiler: Compiler):
        self.setup, self.compiler = setup, compiler
        self.progs: list[_Program] = []

    def prepare(self, batches: Sequence[int], steps: int, env_steps_per_run: float | None, min_windows: int) -> None:
        setup = self.setup
        for b in batches:
            nw = windows_for(b, steps, setup.timing.arm_every, env_steps_per_run, min_windows)
            args = (setup.mx, setup.d0, setup.ctrl, setup.task, world_scales(b, setup.dtype))
            p = self.compiler.add(f"rollout batch {b}", batched_rollout(setup, nw), args, batch=b, n_windows=nw)
            self.progs.append(p)

    def measure(self, repeats: int) -> list[dict[str, Any]]:
        arm_every = self.setup.timing.arm_every
        rows = []
        for p in self.progs:
            runs, out = _time_runs(p.compiled, p.args, repeats)
            run_s = _median(runs)
            n_steps = p.n_windows * arm_every
            row = {
                "batch": p.batch,
                "env_steps_per_s": p.batch * n_steps / run_s,
                "run_s": run_s,
                "runs_s": runs,
                "physics_steps": n_steps,
                "n_windows": p.n_windows,
                "lower_s": p.lower_s,
                "compile_s": p.compile_s,
                "compile_alone": p.alone,
                "memory": _memory_analysis(p.compiled),
                "diverged_worlds": int(np.sum(np.asarray(out["diverged"]))),
                "pos_err_max_m": float(np.max(np.asarray(out["pos_err_max_m"]))),
            }
            rows.append(row)
            _log(f"  batch {p.batch}: {row['env_steps_per_s']:.4g} env-steps/s ({run_s:.3f} s for {n_steps} steps)")
            p.compiled = None
        return sorted(rows, key=lambda r: r["batch"])


def device_counts(n_local: int) -> list[int]:
    """1, 2, 4, 8, ... up to the number of local devices (and that number itself)."""
    out = [n for n in (1, 2, 4, 8, 16, 32, 64) if n <= n_local]
    return out if out[-1] == n_local else [*out, n_local]


class ScalingBench(MjxBench):
    """Env-steps per second against the number of devices: ``per_device`` worlds on each of
    the first n local devices (the batch sharded over them with ``jax.sharding`` by
    :func:`objimp_jax.rollout.shard_worlds`), every device running the horizon a one-device
    run of ``per_device`` worlds runs. Scaling efficiency is the n-device rate over n times
    the one-device rate."""

    def prepare(self, per_device: int, steps: int, env_steps_per_run: float | None, min_windows: int) -> None:
        setup = self.setup
        devs = jax.local_devices()
        nw = windows_for(per_device, steps, setup.timing.arm_every, env_steps_per_run, min_windows)
        for n in device_counts(len(devs)):
            b = per_device * n
            shared = rollout.replicate((setup.mx, setup.d0, setup.ctrl, setup.task), devs[:n])
            args = (*shared, rollout.shard_worlds(world_scales(b, setup.dtype), devs[:n]))
            p = self.compiler.add(f"scaling {n} device(s)", batched_rollout(setup, nw), args, batch=b, n_windows=nw)
            p.n_devices = n
            self.progs.append(p)

    def measure(self, repeats: int) -> dict[str, Any]:
        n_dev = {p.batch: p.n_devices for p in self.progs}
        rows = super().measure(repeats)
        for r in rows:
            r["n_devices"] = n_dev[r["batch"]]
        one = next((r["env_steps_per_s"] for r in rows if r["n_devices"] == 1), None)
        for r in rows:
            r["efficiency"] = r["env_steps_per_s"] / (r["n_devices"] * one) if one else None
        return {"per_device_batch": rows[0]["batch"] // rows[0]["n_devices"] if rows else None, "rows": rows}


# --------------------------------------------------------------------------------------
# The MuJoCo C engine: mujoco.batch.Batch between ticks, the law batched in JAX on the CPU


def _tree_to(tree: Any, device: Any) -> Any:
    return jax.device_put(tree, device)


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
        return jax.vmap(rollout.prime, (0, None, 0))(ctrls, task, sense_b(qp, qv, sd))

    def tick(ctrl, task, s, cs, qp, qv, sd, t, obj, arm):
        # obj and arm are the same for every world: lax.cond runs only the modules that tick.
        sens = sense_b(qp, qv, sd)
        ctrls = jax.vmap(scaled, (None, 0))(ctrl, s)
        obj_b = jax.vmap(rollout.object_tick, (0, None, 0, 0, None))
        cs = jax.lax.cond(obj, lambda c: obj_b(ctrls, task, c, sens, t), lambda c: c, cs)
        cs = jax.lax.cond(arm, lambda c: jax.vmap(rollout.arm_tick)(ctrls, c, sens), lambda c: c, cs)
        return cs, cs.tau.reshape(qp.shape[0], -1)

    _LAW_FNS[key] = (jax.jit(prime), jax.jit(tick))
    return _LAW_FNS[key]


class CBatchLoop:
    """The closed loop of ``nsim`` worlds on the C engine (``mujoco.batch.Batch``, ``nthread``
    threads), the law evaluated for all worlds at once, jitted on the CPU.

    The order of events is that of ``rollout.run_c``: at every step where a module ticks the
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
        self.ctrl = _tree_to(setup.ctrl, cpu)
        self.task = _tree_to(setup.task, cpu)
        self.scales = jax.device_put(world_scales(nsim, setup.dtype), cpu)
        self._prime, self._tick = _law_fns(setup)

    def _read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = self.host_dtype
        return (np.array(self.qpos, f), np.array(self.qvel, f), np.array(self.sensordata, f))

    def reset(self) -> Any:
        """Home state, controller primed as in ``rollout.run_c``; returns the controller state."""
        b, sc = self.batch, self.setup.scene
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[:] = sc.home_qpos
        self.qvel[:] = sc.home_qvel
        self.ctrl_v[:] = 0.0
        b.forward()
        cs = None
        for _ in range(rollout.PRIME_PASSES):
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
            t0 = _now()
            t = np.asarray(step * dt, hd)
            cs, tau = self._tick(self.ctrl, self.task, self.scales, cs, *self._read(), t, np.bool_(obj), np.bool_(arm))
            if arm:
                self.ctrl_v[:, self.act] = np.asarray(tau)
                if trace_world is not None:
                    trace.append(np.array(self.qpos[trace_world, a : a + 3]))
            t1 = _now()
            self.batch.step(nstep=gap)
            t2 = _now()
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
    total = _median([r["total_s"] for r in runs])
    law = _median([r["law_s"] for r in runs])
    phys = _median([r["physics_s"] for r in runs])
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


def check_against_run_c(loop: CBatchLoop, ref: rollout.Rollout) -> dict[str, Any]:
    """World 0 of the batched C loop (the paper's gains) against ``rollout.run_c``: the
    object's position at every arm tick."""
    p_ref = np.asarray(ref.records.obj_pos)
    n_steps = p_ref.shape[0] * loop.setup.timing.arm_every
    trace = np.stack(loop.run(n_steps, trace_world=0)["trace"])
    return {"windows": int(p_ref.shape[0]), "max_abs_obj_pos_diff_m": float(np.abs(trace - p_ref).max())}


class CEngineBench:
    """The closed loop on the C engine: batch loops on all threads and on one, and the
    library's ``rollout.run_c``. ``prepare`` compiles (and may overlap other compilations);
    ``measure`` times."""

    def __init__(self, setup: Setup, cfg: dict[str, Any], cpu: Any):
        self.setup, self.cfg, self.cpu = setup, cfg, cpu

    def prepare(self) -> None:
        setup, cfg, cpu = self.setup, self.cfg, self.cpu
        t = _now()
        self.loop_all = CBatchLoop(setup, cfg["c_nsim"], 0, cpu)
        self.loop_all.warm()
        self.loop_one = CBatchLoop(setup, cfg["c_single_nsim"], 1, cpu)
        self.loop_one.warm()
        with jax.default_device(cpu):
            self.ctrl, self.task = _tree_to(setup.ctrl, cpu), _tree_to(setup.task, cpu)
            # run_c's first call compiles its module-level jits; its records are the reference
            # of the check.
            self.ref = rollout.run_c(setup.scene, self.ctrl, self.task, setup.timing, cfg["check_windows"])
        self.prepare_s = _now() - t

    def _run_c_rate(self) -> dict[str, Any]:
        """Marginal cost per step of ``rollout.run_c`` (one world, JAX calls at each tick): the
        difference of two horizons cancels its set-up (jitting its helpers at each call)."""
        windows = self.cfg["run_c_windows"]
        if not windows:
            return {"windows": None, "run_s": None, "env_steps_per_s": None}
        ts = []
        with jax.default_device(self.cpu):
            for nw in windows:
                best = math.inf
                for _ in range(2):  # its set-up (jitting two helpers) varies: the best of two
                    t = _now()
                    rollout.run_c(self.setup.scene, self.ctrl, self.task, self.setup.timing, nw)
                    best = min(best, _now() - t)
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
        _log(f"  C engine, {a['nthread']} threads, {a['nsim']} worlds: {a['env_steps_per_s']:.4g} env-steps/s")
        out["one_thread"] = bench_c_batch(self.loop_one, cfg["c_windows"], cfg["repeats"])
        o = out["one_thread"]
        _log(f"  C engine, 1 thread, {o['nsim']} worlds: {o['env_steps_per_s']:.4g} env-steps/s")
        out["run_c"] = self._run_c_rate()
        if out["run_c"]["env_steps_per_s"]:
            _log(f"  rollout.run_c: {out['run_c']['env_steps_per_s']:.4g} env-steps/s")
        out["check_against_run_c"] = check_against_run_c(self.loop_one, self.ref)
        return out


# --------------------------------------------------------------------------------------
# The controller alone


class TickBench:
    """One world's object and arm module on the CPU: per jitted call (dispatch included)
    and inside a ``lax.scan`` of ticks (compute alone)."""

    def __init__(self, setup: Setup, n_calls: int, n_scan: int, repeats: int, cpu: Any):
        self.setup, self.n_calls, self.n_scan, self.repeats, self.cpu = setup, n_calls, n_scan, repeats, cpu

    def prepare(self) -> None:
        setup, cpu, n_scan = self.setup, self.cpu, self.n_scan
        with jax.default_device(cpu):
            ctrl, task = _tree_to(setup.ctrl, cpu), _tree_to(setup.task, cpu)
            d = rollout.home_data(setup.scene)
            s = sense(setup.scene, *(jnp.asarray(x, setup.dtype) for x in (d.qpos, d.qvel, d.sensordata)))
            cs = jax.jit(rollout.prime)(ctrl, task, s)  # eager, it would compile op by op
            t0 = jnp.zeros((), setup.dtype)
            self.obj_args, self.arm_args = (ctrl, task, cs, s, t0), (ctrl, cs, s)
            # Plain jitted calls (what a user calling the controller from Python gets); they
            # share their compilation with rollout.run_c's.
            self.obj_j, self.arm_j = jax.jit(rollout.object_tick), jax.jit(rollout.arm_tick)
            t = _now()
            jax.block_until_ready(self.obj_j(*self.obj_args))
            jax.block_until_ready(self.arm_j(*self.arm_args))
            self.call_compile_s = _now() - t

            # Every tick of the scan reads slightly different joint angles, so that nothing
            # of the module can be hoisted out of the loop.
            self.k = k = s.q.shape[0]
            dq = jnp.asarray(1e-6 * np.sin(np.arange(n_scan * k * 6)).reshape(n_scan, k, 6), setup.dtype)
            ts = jnp.asarray(np.arange(n_scan) * setup.timing.object_every * setup.scene.dt, setup.dtype)

            def obj_scan(ctrl, task, cs, s, dq, ts):
                def body(c, x):
                    e, t = x
                    return rollout.object_tick(ctrl, task, c, s.replace(q=s.q + e), t), None

                return jax.lax.scan(body, cs, (dq, ts))[0]

            def arm_scan(ctrl, cs, s, dq):
                def body(c, e):
                    return rollout.arm_tick(ctrl, c, s.replace(q=s.q + e)), None

                return jax.lax.scan(body, cs, dq)[0]

            self.obj_scan_args, self.arm_scan_args = (ctrl, task, cs, s, dq, ts), (ctrl, cs, s, dq)
            self.obj_scan = jax.jit(obj_scan).lower(*self.obj_scan_args).compile()
            self.arm_scan = jax.jit(arm_scan).lower(*self.arm_scan_args).compile()

    def measure(self) -> dict[str, Any]:
        with jax.default_device(self.cpu):  # as in prepare: the jit caches are keyed on it
            return self._measure()

    def _measure(self) -> dict[str, Any]:
        def per_call(f, args):
            jax.block_until_ready(f(*args))
            ts = []
            for _ in range(self.n_calls):
                t = _now()
                jax.block_until_ready(f(*args))
                ts.append(_now() - t)
            return _median(ts)

        obj_call, arm_call = per_call(self.obj_j, self.obj_args), per_call(self.arm_j, self.arm_args)
        o_runs, _ = _time_runs(self.obj_scan, self.obj_scan_args, self.repeats)
        a_runs, _ = _time_runs(self.arm_scan, self.arm_scan_args, self.repeats)
        obj_s, arm_s = _median(o_runs) / self.n_scan, _median(a_runs) / self.n_scan
        return {
            "device": cpu_model(),
            "object_module_us": obj_s * 1e6,
            "arm_module_us": arm_s * 1e6,
            "arm_module_per_arm_us": arm_s * 1e6 / self.k,
            "object_module_call_us": obj_call * 1e6,
            "arm_module_call_us": arm_call * 1e6,
            "call_compile_s": self.call_compile_s,
            "scan_ticks": self.n_scan,
            "paper_object_period_us": PAPER_OBJECT_PERIOD_S * 1e6,
            "paper_arm_period_us": PAPER_ARM_PERIOD_S * 1e6,
            "n_arms": self.k,
            "note": "module_us: inside a lax.scan of ticks (compute, all arms for the arm module);"
            " module_call_us: one jitted call from Python, dispatch included",
        }


# --------------------------------------------------------------------------------------
# Memory


def bench_memory(rows: list[dict[str, Any]], dev: Any) -> dict[str, Any]:
    """Bytes per world from XLA's account of the batched programs, and the device's limit."""
    out: dict[str, Any] = {}
    stats = None
    try:
        stats = dev.memory_stats()
    except Exception:
        stats = None
    if stats:
        out["bytes_limit"] = int(stats.get("bytes_limit", 0)) or None
        out["peak_bytes_in_use"] = int(stats.get("peak_bytes_in_use", 0)) or None
    with_mem = [r for r in rows if r.get("memory")]
    if not with_mem:
        return out
    big = max(with_mem, key=lambda r: r["batch"])
    m = big["memory"]
    total = m["argument_bytes"] + m["output_bytes"] + m["temp_bytes"] - m["alias_bytes"]
    # The shared part (the model, the controller) does not grow with the batch: take the
    # slope between the two largest batches where there are two.
    if len(with_mem) >= 2:
        a, b = sorted(with_mem, key=lambda r: r["batch"])[-2:]

        def tot(r):
            mm = r["memory"]
            return mm["argument_bytes"] + mm["output_bytes"] + mm["temp_bytes"] - mm["alias_bytes"]

        per_world = (
            (tot(b) - tot(a)) / max(b["batch"] - a["batch"], 1) if b["batch"] > a["batch"] else tot(b) / b["batch"]
        )
    else:
        per_world = total / big["batch"]
    out["per_world_bytes"] = float(per_world)
    out["program_bytes_at_largest_batch"] = int(total)
    out["largest_batch_measured"] = int(big["batch"])
    out["by_batch"] = [{"batch": r["batch"], **r["memory"]} for r in with_mem]
    limit = out.get("bytes_limit")
    if limit and per_world > 0:
        fixed = max(total - per_world * big["batch"], 0.0)
        out["largest_batch_estimate"] = int((limit * 0.95 - fixed) // per_world)
        out["largest_batch_note"] = (
            "95% of the allocator's limit over XLA's bytes per world (arguments, outputs, temps)"
        )
    return out


# --------------------------------------------------------------------------------------
# Gradient of a tuning objective


def objective(setup: Setup, n_windows: int) -> Callable:
    """``(theta, mx, d0, ctrl, task, scales) -> J``: mean over worlds and arm ticks of the squared
    position error and internal force, over the paper's bounds; ``theta`` (4,) are the
    log-scales of ``GRAD_GAINS``."""
    run = rollout.make_mjx_rollout(setup.scene, setup.timing, n_windows)

    def one(theta, mx, d0, ctrl, task, s):
        g = ctrl.gains
        e = jnp.exp(theta)
        g = g.replace(kp=g.kp * s * e[0], kv=g.kv * s * e[1], int_kp=g.int_kp * e[2], int_ki=g.int_ki * e[3])
        rec = run(mx, d0, ctrl.replace(gains=g), task).records
        pos = (rec.obj_pos - rec.obj_pos_cmd) / metrics.POS_ERR_BOUND
        f_int = jax.vmap(metrics.internal_wrenches)(rec.grasp_pos_w, rec.grasp_wrench_w, rec.obj_pos)
        return jnp.mean(pos**2) + jnp.mean((f_int[..., :3] / metrics.INT_FORCE_BOUND) ** 2)

    def batched(theta, mx, d0, ctrl, task, s):
        return jnp.mean(jax.vmap(one, in_axes=(None, None, None, None, None, 0))(theta, mx, d0, ctrl, task, s))

    return batched


def value_and_jacfwd(f: Callable) -> Callable:
    """``(theta, *rest) -> (f, df/dtheta)`` in forward mode: one ``jax.jvp`` per parameter,
    vmapped; the primal is computed once."""

    def vg(theta, *rest):
        basis = jnp.eye(theta.shape[0], dtype=theta.dtype)
        val, tangents = jax.vmap(lambda v: jax.jvp(lambda th: f(th, *rest), (theta,), (v,)), out_axes=(None, 0))(basis)
        return val, tangents

    return vg


class GradientBench:
    """Value and gradient of the tuning objective through a short batched rollout."""

    def __init__(self, setup: Setup, compiler: Compiler, batch: int, n_windows: int, mode: str):
        self.setup, self.batch, self.n_windows, self.mode = setup, batch, n_windows, mode
        f = objective(setup, n_windows)
        vg = value_and_jacfwd(f) if mode == "forward" else jax.value_and_grad(f)
        theta = jnp.zeros(len(GRAD_GAINS), setup.dtype)
        args = (theta, setup.mx, setup.d0, setup.ctrl, setup.task, world_scales(batch, setup.dtype))
        self.prog = compiler.add(f"gradient ({mode}) batch {batch}", vg, args, batch=batch, n_windows=n_windows)

    def measure(self, repeats: int, per_batch: list[dict[str, Any]]) -> dict[str, Any]:
        p = self.prog
        runs, (val, grad) = _time_runs(p.compiled, p.args, repeats)
        run_s = _median(runs)
        n_steps = self.n_windows * self.setup.timing.arm_every
        out = {
            "mode": self.mode,
            "method": "jax.jvp per gain, vmapped (jacfwd)" if self.mode == "forward" else "jax.value_and_grad",
            "params": [f"log_scale_{g}" for g in GRAD_GAINS],
            "batch": self.batch,
            "physics_steps": n_steps,
            "lower_s": p.lower_s,
            "compile_s": p.compile_s,
            "run_s": run_s,
            "runs_s": runs,
            "per_world_s": run_s / self.batch,
            "objective": float(val),
            "grad": [float(x) for x in np.asarray(grad)],
            "finite": bool(np.all(np.isfinite(np.asarray(grad))) and np.isfinite(float(val))),
            "memory": _memory_analysis(p.compiled),
        }
        same = [r for r in per_batch if r["batch"] == self.batch]
        if same:
            fwd_s = self.batch * n_steps / same[0]["env_steps_per_s"]
            out["vs_forward_rollout"] = run_s / fwd_s
            out["vs_forward_note"] = "over a forward rollout of the same batch and horizon, at the per_batch rate"
        p.compiled = None
        return out


# --------------------------------------------------------------------------------------
# Profile: physics alone, law alone


def _held_data(setup: Setup) -> Any:
    """MJX home data with the primed controller's holding torques in ``ctrl``."""
    s = sense(setup.scene, setup.d0.qpos, setup.d0.qvel, setup.d0.sensordata)
    cs = jax.jit(rollout.prime)(setup.ctrl, setup.task, s)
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
            c = rollout.object_tick(ctrl, task, c, si, t)
            c = rollout.arm_tick(ctrl, c, si)
            rec = rollout.record(scene, task, c, si, site_xpos, site_xmat, t)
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
        default_mx = rollout.mjx_home(setup.scene, setup.dtype)[0]
        variants = {
            "physics_speed_solver": setup.mx,
            "physics_default_solver": default_mx,
            "physics_four_linesearch_steps": apply_solver(default_mx, {"iterations": 1, "ls_iterations": 4}),
            "physics_no_sensors": apply_solver(setup.mx, {"disable": ["sensor"]}),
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
            runs, _ = _time_runs(p.compiled, p.args, repeats)
            run_s = _median(runs)
            r = {"run_s": run_s, "lower_s": p.lower_s, "compile_s": p.compile_s}
            if k == "law":
                r["windows"] = self.n_windows
                r["per_window_s"] = run_s / self.n_windows
                r["per_env_step_equivalent_s"] = run_s / (self.n_windows * self.setup.timing.arm_every * self.batch)
                _log(f"  law alone: {r['per_window_s'] * 1e3:.3f} ms per window of {self.batch} worlds")
            else:
                r["solver"] = solver_settings(p.args[0])
                r["env_steps_per_s"] = self.batch * self.n_steps / run_s
                _log(f"  {k}: {r['env_steps_per_s']:.4g} env-steps/s")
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


# --------------------------------------------------------------------------------------
# Figure 4 at the bench's settings, and the solver check


def run_fig4(setup: Setup) -> dict[str, Any]:
    """The whole figure-4 run (one world) at the setup's precision and solver settings."""
    exp, scene, timing = setup.exp, setup.scene, setup.timing
    n_windows = round(exp.duration / (timing.arm_every * scene.dt))
    fn = jax.jit(rollout.make_mjx_rollout(scene, timing, n_windows))
    t = _now()
    compiled, _ = _compile_timed(fn.lower(setup.mx, setup.d0, setup.ctrl, setup.task))
    compile_s = _now() - t  # tracing included
    t = _now()
    out = jax.block_until_ready(compiled(setup.mx, setup.d0, setup.ctrl, setup.task))
    run_s = _now() - t
    m = reproduce.experiment_metrics(exp, out)
    return {
        "solver": solver_settings(setup.mx),
        "precision": str(np.dtype(setup.dtype)),
        "compile_s": compile_s,
        "run_s": run_s,
        "metrics": reproduce.jsonable(m),
        "obj_pos": np.asarray(out.records.obj_pos),
    }


class Fig4Bench:
    """The whole figure-4 run (one world) at the bench's precision and solver settings."""

    def __init__(self, setup: Setup, compiler: Compiler):
        self.setup = setup
        exp, scene, timing = setup.exp, setup.scene, setup.timing
        n_windows = round(exp.duration / (timing.arm_every * scene.dt))
        fn = rollout.make_mjx_rollout(scene, timing, n_windows)
        self.prog = compiler.add("figure 4 (whole run)", fn, (setup.mx, setup.d0, setup.ctrl, setup.task))

    def measure(self) -> dict[str, Any]:
        p = self.prog
        t = _now()
        out = jax.block_until_ready(p.compiled(*p.args))
        run_s = _now() - t
        p.compiled = None
        return {
            "solver": solver_settings(self.setup.mx),
            "precision": str(np.dtype(self.setup.dtype)),
            "lower_s": p.lower_s,
            "compile_s": p.compile_s,
            "run_s": run_s,
            "metrics": reproduce.jsonable(reproduce.experiment_metrics(self.setup.exp, out)),
        }


METRIC_BOUNDS = {
    "pos_err_max_m": metrics.POS_ERR_BOUND,
    "int_force_max_N": metrics.INT_FORCE_BOUND,
    "int_moment_max_Nm": metrics.INT_MOMENT_BOUND,
    "int_force_y_max_N": metrics.INT_FORCE_BOUND,
    "rot_err_max_rad": None,
}


def compare_metrics(ref: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """Per metric: the largest relative change over its components, and the largest change
    as a fraction of the paper's bound."""
    out = {}
    for k, bound in METRIC_BOUNDS.items():
        if k not in ref:
            continue
        a, b = np.atleast_1d(np.asarray(ref[k], float)), np.atleast_1d(np.asarray(new[k], float))
        rel = np.abs(b - a) / np.maximum(np.abs(a), 1e-30)
        out[k] = {
            "ref": ref[k],
            "new": new[k],
            "max_rel_change": float(rel.max()),
            "max_rel_change_of_peak": float(np.abs(b.max() - a.max()) / max(abs(a.max()), 1e-30)),
            "max_change_over_bound": float(np.abs(b - a).max() / bound) if bound else None,
        }
    out["pass_same"] = bool(ref.get("pass") == new.get("pass"))
    return out


def solver_check(variants: dict[str, dict[str, Any]], precisions: Sequence[str]) -> dict[str, Any]:
    """Figure 4 with the default solver and with each variant, at each precision. A
    variant is solver options (see :func:`apply_solver`) and optionally ``kp_scale``, a
    factor on the target stiffness and damping."""
    out: dict[str, Any] = {"experiment": EXPERIMENT, "runs": {}, "comparisons": {}}
    for prec in precisions:
        # float32 runs with 64-bit types off, as the bench does (MJX would promote otherwise).
        jax.config.update("jax_enable_x64", prec == "float64")
        dtype = jnp.float64 if prec == "float64" else jnp.float32
        ref = None
        for name, variant in {"default": {}, **variants}.items():
            variant = dict(variant)
            kp_scale = variant.pop("kp_scale", None)
            _log(f"  fig4, {prec}, {name}: solver {variant or 'MJX defaults'}, kp scale {kp_scale or 1}")
            setup = make_setup(dtype, variant)
            if kp_scale is not None:  # a control: the same solver, a tiny change of the gains
                setup = dataclasses.replace(setup, ctrl=scaled(setup.ctrl, jnp.asarray(kp_scale, dtype)))
            r = run_fig4(setup)
            r["kp_scale"] = kp_scale
            key = f"{prec}/{name}"
            pos = r.pop("obj_pos")
            out["runs"][key] = r
            _log(f"    {json.dumps(r['metrics'])}")
            if name == "default":
                ref, ref_pos = r, pos
            else:
                c = compare_metrics(ref["metrics"], r["metrics"])
                c["max_abs_obj_pos_diff_m"] = float(np.abs(pos - ref_pos).max())
                out["comparisons"][key] = c
    return out


# --------------------------------------------------------------------------------------
# The run


def _parse_batches(s: str | None) -> tuple[int, ...] | None:
    if not s:
        return None
    try:
        b = tuple(int(x) for x in s.split(",") if x.strip())
    except ValueError:
        raise ObjimpError(f"--batches: expected comma-separated positive integers, got {s!r}") from None
    if not b or any(x <= 0 for x in b):
        raise ObjimpError(f"--batches: expected comma-separated positive integers, got {s!r}")
    return b


def _parse_sections(s: str | None, default: Sequence[str]) -> tuple[str, ...]:
    if not s:
        return tuple(default)
    out = tuple(x.strip() for x in s.split(",") if x.strip())
    bad = [x for x in out if x not in SECTIONS]
    if bad:
        raise ObjimpError(f"--sections: unknown section {bad[0]!r}; known: {', '.join(SECTIONS)}")
    return out


def _write(path: pathlib.Path | None, doc: dict[str, Any]) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic | np.ndarray):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _targets(doc: dict[str, Any]) -> dict[str, Any]:
    t: dict[str, Any] = {}
    best = doc.get("best") or {}
    if best:
        t["env_steps_per_s_ge_5M"] = best["env_steps_per_s"] >= 5e6
    if doc.get("ratio_vs_cpu_batch") is not None:
        t["ratio_vs_cpu_batch_ge_10"] = doc["ratio_vs_cpu_batch"] >= 10
    if doc.get("compile_s") is not None:
        t["compile_le_30s"] = doc["compile_s"] <= 30
    tick = doc.get("controller_tick")
    if tick:
        t["controller_tick_le_20us"] = max(tick["object_module_us"], tick["arm_module_us"]) <= 20
    return t


def table(doc: dict[str, Any]) -> str:
    lines = [f"objimp bench: {doc['device']} ({doc['platform']}), {doc['precision']}, solver {doc['solver']}"]
    lines.append(f"{'batch':>8} {'steps':>6} {'env-steps/s':>13} {'run s':>9} {'compile s':>10}")
    for r in doc.get("per_batch", []):
        conc = "" if r["compile_alone"] else "*"
        lines.append(
            f"{r['batch']:>8} {r['physics_steps']:>6} {r['env_steps_per_s']:>13.4g} {r['run_s']:>9.4f} "
            f"{r['lower_s'] + r['compile_s']:>9.1f}{conc}"
        )
    if doc.get("best"):
        lines.append(f"best: batch {doc['best']['batch']}, {doc['best']['env_steps_per_s']:.4g} env-steps/s")
    c = doc.get("c_engine")
    if c:
        lines.append(
            f"C engine: {c['all_threads']['env_steps_per_s']:.4g} env-steps/s on {c['all_threads']['nthread']} threads"
            f" (law {c['all_threads']['law_share']:.0%}), {c['one_thread']['env_steps_per_s']:.4g} on 1 thread"
            + (f", run_c {c['run_c']['env_steps_per_s']:.4g}" if c["run_c"]["env_steps_per_s"] else "")
        )
    if doc.get("ratio_vs_cpu_batch") is not None:
        lines.append(f"ratio vs C engine on all threads: {doc['ratio_vs_cpu_batch']:.3g}x")
    t = doc.get("controller_tick")
    if t:
        lines.append(
            f"controller tick (CPU): object {t['object_module_us']:.1f} us (call {t['object_module_call_us']:.1f}),"
            f" arm {t['arm_module_us']:.1f} us (call {t['arm_module_call_us']:.1f});"
            f" paper periods {t['paper_object_period_us']:.0f} / {t['paper_arm_period_us']:.0f} us"
        )
    m = doc.get("memory")
    if m and m.get("per_world_bytes"):
        est = m.get("largest_batch_estimate")
        lines.append(f"memory: {m['per_world_bytes'] / 1024:.1f} KiB per world; largest batch ~ {est}")
    for key in ("gradient", "gradient_reverse"):
        g = doc.get(key)
        if g:
            vs = f", {g['vs_forward_rollout']:.2g}x a forward rollout" if g.get("vs_forward_rollout") else ""
            lines.append(
                f"{key}: {g['method']}, batch {g['batch']} x {g['physics_steps']} steps: {g['run_s']:.3f} s"
                f" (compile {g['lower_s'] + g['compile_s']:.1f} s){vs}"
            )
    p = doc.get("profile")
    if p and "breakdown" in p:
        b = p["breakdown"]
        if "physics_share" in b:
            lines.append(
                f"profile at batch {p['batch']}: physics {b['physics_share']:.0%} (sensors"
                f" {b['of_which_sensors_s'] / b['closed_loop_s_per_env_step']:.0%}), law {b['law_share']:.0%},"
                f" rest {b['rest_share']:.0%}"
            )
    sc = doc.get("scaling")
    if sc and sc.get("rows"):
        lines.append(
            "scaling: "
            + ", ".join(
                f"{r['n_devices']} device(s) {r['env_steps_per_s']:.4g} env-steps/s"
                + (f" ({r['efficiency']:.0%})" if r["efficiency"] is not None else "")
                for r in sc["rows"]
            )
        )
    if any(not r["compile_alone"] for r in doc.get("per_batch", [])):
        lines.append("* compiled beside other compilations")
    if doc.get("targets"):
        lines.append("targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in doc["targets"].items()))
    if doc.get("skipped"):
        lines.append("skipped: " + ", ".join(doc["skipped"]))
    return "\n".join(lines)


def run(
    device: str | None = None,
    quick: bool = False,
    out: str | None = None,
    batches: str | None = None,
    steps: int | None = None,
    repeats: int | None = None,
    sections: str | None = None,
    budget_s: float | None = None,
    compile_workers: int | None = None,
    precision: str = "float32",
    matmul_precision: str | None = "highest",
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON document (also written to ``out``)."""
    t_start = _now()
    if precision not in ("float32", "float64"):
        raise ObjimpError(f"--precision: expected float32 or float64, got {precision!r}")
    jax.config.update("jax_enable_x64", precision == "float64")
    if matmul_precision:
        jax.config.update("jax_default_matmul_precision", matmul_precision)
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    cfg = dict(QUICK if quick else FULL)
    if batches:
        cfg["batches"] = _parse_batches(batches)
    if steps is not None:
        if steps <= 0:
            raise ObjimpError(f"--steps: expected a positive number of physics steps, got {steps}")
        cfg["steps"] = steps
        cfg["env_steps_per_run"] = None
    if repeats is not None:
        if repeats < 1:
            raise ObjimpError(f"--repeats: expected at least 1, got {repeats}")
        cfg["repeats"] = repeats
    dev = jax.devices()[0]
    if device == "gpu" and dev.platform != "gpu":
        raise ObjimpError("--device gpu: no GPU is visible to JAX")
    on_gpu = dev.platform == "gpu"
    secs = _parse_sections(sections, QUICK_SECTIONS if quick else (GPU_SECTIONS if on_gpu else CPU_SECTIONS))
    workers = compile_workers if compile_workers is not None else (4 if on_gpu else 1)
    cpu = jax.devices("cpu")[0]
    out_path = pathlib.Path(out) if out else None

    _COMPILER_OPTIONS.clear()
    if quick:
        _COMPILER_OPTIONS.update(QUICK_COMPILER_OPTIONS)
    setup = make_setup(dtype, SPEED_SOLVER)
    doc: dict[str, Any] = {
        "device": device_name(dev),
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "law_in_loop": True,
        "experiment": EXPERIMENT,
        "scene": setup.exp.scene,
        "quick": quick,
        "precision": precision,
        "matmul_precision": matmul_precision,
        "solver": solver_settings(setup.mx),
        "solver_default": solver_settings(rollout.mjx_home(setup.scene, dtype)[0]),
        "timing": {
            "physics_dt_s": setup.scene.dt,
            "object_every": setup.timing.object_every,
            "arm_every": setup.timing.arm_every,
        },
        "gain_spread": GAIN_SPREAD,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()},
        "sections": list(secs),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "mjx_compiler_options": dict(_COMPILER_OPTIONS),
        "versions": versions(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "host_cpu": cpu_model(),
        "cpu_threads": os.cpu_count(),
        "per_batch": [],
        "best": None,
        "compile_s": None,
        "cpu_batch_env_steps_per_s": None,
        "ratio_vs_cpu_batch": None,
        "skipped": [],
    }
    _log(f"objimp bench on {doc['device']} ({dev.platform}); sections {', '.join(secs)}")

    t_section = [_now()]

    def finish_section(name: str) -> None:
        doc.setdefault("section_s", {})[name] = _now() - t_section[0]
        t_section[0] = _now()
        doc["elapsed_s"] = _now() - t_start
        doc["targets"] = _targets(doc)
        _write(out_path, doc)

    def skip(name: str, why: str) -> None:
        doc["skipped"].append(f"{name} ({why})")
        _log(f"skipping {name}: {why}")

    # Compile phase: every program is traced here, in the order of the sections, and
    # compiled on worker threads while the next is traced (the first one alone); the CPU
    # sections compile their law meanwhile.
    compiler = Compiler(workers, first_alone=not quick)
    mjx_b = c_b = tick_b = grad_b = prof_b = fig_b = rev_b = None
    if "mjx" in secs:
        _log("tracing and compiling")
        mjx_b = MjxBench(setup, compiler)
        mjx_b.prepare(cfg["batches"], cfg["steps"], cfg["env_steps_per_run"], cfg["min_windows"])

    def prepared(name: str, make: Callable[[], Any]) -> Any:
        """Trace (and start compiling) one section; an error is recorded, not fatal."""
        try:
            return make()
        except Exception as e:
            doc.setdefault("errors", {})[name] = f"{type(e).__name__}: {str(e)[:800]}"
            _log(f"{name} failed while tracing: {type(e).__name__}: {str(e)[:300]}")
            return None

    if "gradient" in secs:
        grad_b = prepared(
            "gradient", lambda: GradientBench(setup, compiler, cfg["grad_batch"], cfg["grad_windows"], "forward")
        )
    if "profile" in secs:
        pb = cfg.get("profile_batch")
        pb = pb if pb in cfg["batches"] else max(cfg["batches"])  # beside a closed-loop measurement
        nw = windows_for(pb, cfg["steps"], setup.timing.arm_every, cfg["env_steps_per_run"], cfg["min_windows"])
        prof_b = prepared("profile", lambda: ProfileBench(setup, compiler, pb, nw * setup.timing.arm_every))
    if "fig4" in secs:
        fig_b = prepared("fig4", lambda: Fig4Bench(setup, compiler))
    scale_b = None
    if "scaling" in secs:

        def scaling_prepare() -> ScalingBench:
            b = ScalingBench(setup, compiler)
            b.prepare(cfg["scaling_per_device"], cfg["steps"], cfg["env_steps_per_run"], cfg["min_windows"])
            return b

        scale_b = prepared("scaling", scaling_prepare)
    if "gradient_reverse" in secs:
        rev_b = prepared(
            "gradient_reverse",
            lambda: GradientBench(setup, compiler, cfg["rev_batch"], cfg["grad_windows"], "reverse"),
        )

    def c_prepare() -> CEngineBench:
        _log("MuJoCo C engine: compiling the batched law")
        b = CEngineBench(setup, cfg, cpu)
        b.prepare()
        return b

    def tick_prepare() -> TickBench:
        _log("controller alone (CPU): compiling")
        b = TickBench(setup, cfg["tick_calls"], cfg["tick_scan"], cfg["repeats"], cpu)
        b.prepare()
        return b

    if "c_engine" in secs:
        c_b = prepared("c_engine", c_prepare)
    if "controller_tick" in secs:
        tick_b = prepared("controller_tick", tick_prepare)
    deadline = None if budget_s is None else t_start + 0.75 * budget_s
    late = compiler.wait(deadline)
    for name in late:
        skip(name, "still compiling at the time budget")
    doc["compiling_during_runs"] = late
    for name, err in compiler.errors.items():
        doc.setdefault("errors", {})[name] = err
    finish_section("compile_phase")

    def ready(b: Any) -> bool:
        progs = [b.prog] if hasattr(b, "prog") else list(b.progs.values() if isinstance(b.progs, dict) else b.progs)
        return all(p.compiled is not None for p in progs)

    def in_budget(name: str, est_s: float) -> bool:
        if budget_s is None or _now() - t_start + est_s <= budget_s:
            return True
        skip(name, "time budget")
        return False

    def guarded(name: str, fn: Callable[[], None]) -> None:
        """Run one section's measurement; an error is recorded and the next section runs."""
        try:
            fn()
        except Exception as e:
            import traceback

            doc.setdefault("errors", {})[name] = f"{type(e).__name__}: {str(e)[:800]}"
            _log(f"{name} failed: {type(e).__name__}: {str(e)[:300]}")
            traceback.print_exc()
        finish_section(name)

    def m_mjx() -> None:
        _log("MJX closed loop, batched: runs")
        mjx_b.progs = [p for p in mjx_b.progs if p.compiled is not None]
        rows = mjx_b.measure(cfg["repeats"])
        doc["per_batch"] = rows
        if rows:
            best = max(rows, key=lambda r: r["env_steps_per_s"])
            doc["best"] = {"batch": best["batch"], "env_steps_per_s": best["env_steps_per_s"]}
            first = next((r for r in rows if r["compile_alone"]), rows[0])
            doc["compile_s"] = first["lower_s"] + first["compile_s"]
            doc["compile"] = {
                "batch": first["batch"],
                "lower_s": first["lower_s"],
                "xla_compile_s": first["compile_s"],
                "alone": first["compile_alone"],
            }

    def m_c() -> None:
        _log("MuJoCo C engine: runs")
        c = c_b.measure()
        doc["c_engine"] = c
        doc["cpu_batch_env_steps_per_s"] = c["all_threads"]["env_steps_per_s"]
        doc["cpu_batch_threads"] = c["all_threads"]["nthread"]
        doc["cpu_single_thread_env_steps_per_s"] = c["one_thread"]["env_steps_per_s"]
        if doc["best"]:
            doc["ratio_vs_cpu_batch"] = doc["best"]["env_steps_per_s"] / doc["cpu_batch_env_steps_per_s"]

    def m_tick() -> None:
        _log("controller alone (CPU): runs")
        doc["controller_tick"] = tick_b.measure()

    def m_grad() -> None:
        _log("gradient, forward mode: runs")
        doc["gradient"] = grad_b.measure(cfg["repeats"], doc["per_batch"])

    def m_prof() -> None:
        _log("profile: runs")
        rate = next((r["env_steps_per_s"] for r in doc["per_batch"] if r["batch"] == prof_b.batch), None)
        doc["profile"] = prof_b.measure(cfg["repeats"], rate)

    def m_fig() -> None:
        _log("figure 4, whole run: run")
        doc["fig4"] = fig_b.measure()

    def m_scaling() -> None:
        _log("scaling over devices: runs")
        doc["scaling"] = scale_b.measure(cfg["repeats"])

    def m_rev() -> None:
        _log("gradient, reverse mode: runs")
        doc["gradient_reverse"] = rev = rev_b.measure(cfg["repeats"], doc["per_batch"])
        fwd = doc.get("gradient")
        if fwd and fwd["batch"] == rev["batch"]:
            a, b = np.asarray(fwd["grad"]), np.asarray(rev["grad"])
            rev["rel_diff_vs_forward"] = float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-30))

    # Measure phase, in the order of the sections.
    if mjx_b is not None:
        guarded("mjx", m_mjx)
    if c_b is not None and in_budget("c_engine", 40):
        guarded("c_engine", m_c)
    if tick_b is not None:
        guarded("controller_tick", m_tick)
    if "memory" in secs:
        guarded("memory", lambda: doc.update(memory=bench_memory(doc["per_batch"], dev)))
    if grad_b is not None and ready(grad_b) and in_budget("gradient", 20):
        guarded("gradient", m_grad)
    if prof_b is not None and ready(prof_b) and in_budget("profile", 30):
        guarded("profile", m_prof)
    if fig_b is not None and ready(fig_b) and in_budget("fig4", 30):
        guarded("fig4", m_fig)
    if scale_b is not None and ready(scale_b) and in_budget("scaling", 30):
        guarded("scaling", m_scaling)
    if rev_b is not None and ready(rev_b) and in_budget("gradient_reverse", 30):
        guarded("gradient_reverse", m_rev)

    doc["elapsed_s"] = _now() - t_start
    doc["targets"] = _targets(doc)
    _write(out_path, doc)
    _log(table(doc))
    return doc


def main_from_args(args: argparse.Namespace) -> int:
    if getattr(args, "solver_check", False):
        jax.config.update("jax_enable_x64", True)
        if args.matmul_precision:
            jax.config.update("jax_default_matmul_precision", args.matmul_precision)
        doc = {
            "device": device_name(jax.devices()[0]),
            "platform": jax.devices()[0].platform,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "versions": versions(),
            "speed_solver": SPEED_SOLVER,
            **solver_check(CHECK_VARIANTS, (args.precision,) if args.precision else ("float64", "float32")),
        }
        _write(pathlib.Path(args.out) if args.out else None, doc)
        for k, c in doc["comparisons"].items():
            worst = max(v["max_rel_change_of_peak"] for v in c.values() if isinstance(v, dict))
            _log(f"{k}: largest change of a peak metric {worst:.3%}; same pass: {c['pass_same']}")
        return 0
    doc = run(
        device=args.device,
        quick=args.quick,
        out=args.out,
        batches=args.batches,
        steps=args.steps,
        repeats=args.repeats,
        sections=args.sections,
        budget_s=args.budget,
        compile_workers=args.compile_workers,
        precision=args.precision or "float32",
        matmul_precision=args.matmul_precision,
    )
    if doc.get("compiling_during_runs"):
        # Compilations of skipped sections are still running on worker threads, which the
        # interpreter would wait for: everything is written, leave now.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.bench``: the same as ``objimp bench``."""
    from objimp_jax import cli

    return cli.main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
