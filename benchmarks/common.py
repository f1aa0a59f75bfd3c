"""What every section of the bench shares: the figure-4 closed loop ready to run (:class:`Setup`,
the speed solver settings, the per-world gain factors, the arm windows per run) and small tools
(timing, XLA's memory account, versions, device names, logging)."""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import controller, mjx_loop
from objimp_jax.backends import cpu_model
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene
from objimp_jax.solvers import SOLVERS, apply_options

EXPERIMENT = "fig4"
# Solver settings used for speed, chosen on evidence (BENCHMARKS.md, ``--solver-check``): the
# welds are the only active constraints of figure 4, so the constraint cost is quadratic and
# Newton's first step, with the line search's first point, is exact.
SPEED_SOLVER: dict[str, Any] = SOLVERS["newton1"]
GAIN_SPREAD = 0.1  # each world's kp and kv are scaled by a factor in [1 - spread, 1 + spread]


# --------------------------------------------------------------------------------------
# Setup


@dataclasses.dataclass(frozen=True)
class Setup:
    """The figure-4 closed loop, ready to run: scene, controller, task and MJX model/data."""

    exp: paper.Experiment
    scene: Any
    timing: controller.Timing
    ctrl: controller.Controller
    task: Any
    mx: Any
    d0: Any
    dtype: Any
    solver: dict[str, Any]


def make_setup(dtype: Any = jnp.float32, solver: dict[str, Any] | None = None, name: str = EXPERIMENT) -> Setup:
    exp = paper.get(name)
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    timing = paper.timing_for(exp)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
    task = paper.build_task(exp, scene, dtype)
    mx, d0 = mjx_loop.mjx_home(scene, dtype)
    mx = apply_options(mx, solver)
    return Setup(exp, scene, timing, ctrl, task, mx, d0, dtype, dict(solver or {}))


def world_scales(batch: int, dtype: Any) -> jax.Array:
    """(batch,) gain factors in [1 - GAIN_SPREAD, 1 + GAIN_SPREAD]; world 0 has the paper's gains."""
    return jnp.asarray(1.0 + GAIN_SPREAD * np.sin(np.arange(batch)), dtype)


def scaled(ctrl: controller.Controller, s: jax.Array) -> controller.Controller:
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


def now() -> float:
    """``time.perf_counter()``: the clock of every timing of the bench."""
    return time.perf_counter()


def median(xs: Sequence[float]) -> float:
    """The median of ``xs``, as a float."""
    return float(statistics.median(xs))


def memory_analysis(compiled: Any) -> dict[str, int] | None:
    """XLA's account of a compiled program's bytes (arguments, outputs, temporaries, aliases);
    ``None`` where the backend gives none."""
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


def time_runs(compiled: Callable, args: Sequence[Any], repeats: int, warmup: int = 1) -> tuple[list[float], Any]:
    """``repeats`` timed runs of ``compiled(*args)`` after ``warmup`` untimed ones, each ending in
    ``jax.block_until_ready``; returns the run times and the last output."""
    out = None
    for _ in range(warmup):
        out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        t = now()
        out = jax.block_until_ready(compiled(*args))
        runs.append(now() - t)
    return runs, out


def device_name(dev: Any) -> str:
    """The card's name as the driver reports it (the CPU's model on the CPU)."""
    return cpu_model() if dev.platform == "cpu" else str(dev.device_kind)


def log(msg: str) -> None:
    """Print a progress line at once."""
    print(msg, flush=True)


def tree_to(tree: Any, device: Any) -> Any:
    """``tree`` (arrays, pytrees) put on ``device``."""
    return jax.device_put(tree, device)
