"""Run one of the paper's experiments and write its trajectory, metrics and figure.

Outputs in DIR: ``trajectory.npz`` (the records, with the names of the scene and the
experiment; ``objimp render`` draws it), ``metrics.json`` (every bound with its value, and
a top-level ``pass``) and ``<name>.png``. They are written into a temporary folder beside
DIR and moved into place only when complete, so a failed run leaves DIR as it was.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import c_loop, controller, metrics, mjx_loop, outputs, plant, programs, records, solvers
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene

ENGINES = ("mjx", "c")


def run_experiment(
    name: str | paper.Experiment,
    engine: str = "mjx",
    dtype: Any = jnp.float64,
    coulomb_scale: float | None = None,
    gains: dict[str, Any] | None = None,
    solver: str | None = None,
) -> dict[str, Any]:
    """Simulate one experiment (by name, or an :class:`~objimp_jax.experiments.paper.Experiment`,
    e.g. one with a shorter duration); returns records, metrics and timings.

    ``coulomb_scale`` overrides the experiment's factor on the arms' Coulomb friction;
    ``gains`` (keyword arguments of :func:`objimp_jax.params.make_gains`, e.g. the
    ``[gains]`` table of a ``tuned_gains.toml``) override the experiment's gains;
    ``solver`` (:data:`objimp_jax.solvers.SOLVERS`) the experiment's solver setting on MJX
    (the C engine, the reference, always runs MuJoCo's own solver).
    """
    if engine not in ENGINES:
        raise ObjimpError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
    exp = paper.get(name) if isinstance(name, str) else name
    if coulomb_scale is not None:
        exp = dataclasses.replace(exp, coulomb_scale=float(coulomb_scale))
    if gains:
        exp = dataclasses.replace(exp, gains={**exp.gains, **gains})
    if solver is not None:
        exp = dataclasses.replace(exp, solver=solvers.check_solver(solver))
    timing = paper.timing_for(exp)
    scene, _ = _compiled(bool(jax.config.jax_enable_x64), exp.scene, exp.coulomb_scale, timing, exp.duration, engine)
    n_windows = timing.windows(exp.duration, scene.dt)
    t_start = time.perf_counter()
    if engine == "mjx":
        program, args = mjx_program(exp, dtype)
        t_compiled = time.perf_counter()
        out = jax.block_until_ready(program(*args))
    else:
        program = None
        ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
        t_compiled = t_start
        out = c_loop.run_c(scene, ctrl, paper.build_task(exp, scene, dtype), timing, n_windows)
    t_end = time.perf_counter()
    m = experiment_metrics(exp, out, scene.nominal.grasps)
    return {
        "experiment": exp,
        "scene": scene,
        "rollout": out,
        "metrics": m,
        "engine": engine,
        "solver": exp.solver if engine == "mjx" else "mujoco",
        "compile_s": t_compiled - t_start,
        "run_s": t_end - t_compiled,
        "program": None if program is None else program.record(),
    }


def mjx_program(exp: paper.Experiment, dtype: Any = jnp.float64) -> tuple[programs.Program, tuple]:
    """The compiled single-world MJX rollout of ``exp`` and its arguments ``(mx, d0, ctrl,
    task, noise, key)`` (the experiment's gains, solver setting and task, the home state,
    sensors without noise): :func:`world_program`'s, which ``objimp replay`` runs too.
    """
    timing = paper.timing_for(exp)
    scene, _ = _compiled(bool(jax.config.jax_enable_x64), exp.scene, exp.coulomb_scale, timing, exp.duration, "mjx")
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
    task = paper.build_task(exp, scene, dtype)
    mx, d0 = mjx_loop.mjx_home(scene, dtype)
    noise = plant.SensorNoise.none(scene.k, dtype)
    args = (solvers.apply_solver(mx, exp.solver), d0, ctrl, task, noise, jax.random.PRNGKey(0))
    return world_program(exp, timing, args, dtype), args


def world_program(exp: paper.Experiment, timing: controller.Timing, args: tuple, dtype: Any) -> programs.Program:
    """The compiled single-world MJX rollout of ``exp``'s scene and length for ``args``
    ``(mx, d0, ctrl, task, noise, key[, delay, jitter])`` (:func:`objimp_jax.mjx_loop.make_mjx_rollout`).

    One program per scene, horizon, timing, argument structure (the solver setting is part
    of the model's) and dtype, shared by ``objimp reproduce`` and ``objimp replay`` and by
    the experiments of one scene and duration (fig4 and fig4-rot); ``source`` is
    ``"memory"`` where it was compiled earlier in the process.
    """
    scene, (fn, executables) = _compiled(
        bool(jax.config.jax_enable_x64), exp.scene, exp.coulomb_scale, timing, exp.duration, "mjx"
    )
    key = jax.tree_util.tree_structure(args), dtype
    if key not in executables:
        parts = {"scene": exp.scene, "coulomb_scale": exp.coulomb_scale,
                 "n_windows": timing.windows(exp.duration, scene.dt), "timing": timing.key()}  # fmt: skip
        executables[key] = programs.compile_program("rollout", fn, args, parts)
        return executables[key]
    return dataclasses.replace(executables[key], source="memory", trace_s=0.0, compile_s=0.0)


@functools.cache
def _compiled(
    x64: bool, scene_name: str, coulomb_scale: float, timing: controller.Timing, duration: float, engine: str
):
    """The scene, the jitted rollout and its compiled executables (by argument structure),
    shared by experiments with the same scene and length: fig4 and fig4-rot compile once.
    ``x64``: JAX's x64 mode, in which the scene's models are built (see
    :func:`objimp_jax.engine.scene`)."""
    scene = load_scene(scene_name, coulomb_scale=coulomb_scale)
    fn = (mjx_loop.make_mjx_rollout(scene, timing, timing.windows(duration, scene.dt)), {}) if engine == "mjx" else None
    return scene, fn


def experiment_metrics(exp: paper.Experiment, out: records.Rollout, grasps=None) -> dict[str, Any]:
    """:func:`objimp_jax.metrics.rollout_metrics` of one run against the experiment's
    bounds, as numpy (``grasps``: the scene's, for the internal wrench at non-rigid grasps)."""
    return jax.tree_util.tree_map(np.asarray, metrics.rollout_metrics(exp.kind, out, grasps, exp.bounds))


def jsonable(m: dict[str, Any]) -> dict[str, Any]:
    """Metrics (arrays) as JSON values: lists, floats and bools."""
    out = {}
    for k, v in m.items():
        v = np.asarray(v)
        out[k] = v.tolist() if v.ndim else (bool(v) if v.dtype == bool else float(v))
    return out


def bounds_text(kind: str, b: metrics.Bounds = metrics.PAPER_BOUNDS) -> dict[str, str]:
    """The bounds of an experiment of ``kind`` (``"free"`` or ``"contact"``), as metrics.json
    states them."""
    limits = zip(metrics.SELF_MOTION_METRICS, b.self_motion_limits, ("rad/s", "rad"), strict=True)
    own = {name: f"< {bound} {unit}, every redundant arm" for name, bound, unit in limits if bound is not None}
    if kind == "free":
        return {
            "pos_err_max_m": f"< {b.pos_err} m on every axis",
            "int_force_max_N": f"< {b.int_force} N on every axis (error from the commanded internal force)",
            "int_moment_max_Nm": f"< {b.int_moment} N m on every axis (same)",
            **own,
        }
    return {
        "contact_force_err_max_N": f"|F - {b.force_cmd}| < {b.force_tol} N from {b.settle_after_contact} s after "
        "first contact",
        "int_force_max_N": f"< {b.int_force} N on every axis over the whole run, the impact included",
        "held_after_contact_s": f">= {b.hold_after_contact} s",
        **own,
    }


# The paper's bounds as metrics.json states them, by kind.
BOUNDS = {kind: bounds_text(kind) for kind in ("free", "contact")}


def write_outputs(result: dict[str, Any], out_dir: pathlib.Path) -> None:
    """Write trajectory.npz, metrics.json and the figure into ``out_dir``, all or none
    (:func:`objimp_jax.outputs.write_files`). The trajectory names its scene and experiment
    (``scene``, ``experiment``), for ``objimp render``."""
    exp: paper.Experiment = result["experiment"]
    rec = jax.tree_util.tree_map(np.asarray, result["rollout"].records)
    traj = io.BytesIO()
    np.savez_compressed(
        traj,
        t=rec.t,
        obj_pos=rec.obj_pos,
        obj_pos_cmd=rec.obj_pos_cmd,
        obj_quat=rec.obj_quat,
        obj_quat_cmd=rec.obj_quat_cmd,
        grasp_pos_w=rec.grasp_pos_w,
        grasp_wrench_w=rec.grasp_wrench_w,
        grasp_wrench_cmd_w=rec.grasp_wrench_cmd_w,
        env_wrench_w=rec.env_wrench_w,
        q=rec.q,
        tau=rec.tau,
        f_ext_hat_w=rec.f_ext_hat_w,
        scale=rec.scale,
        in_contact=rec.in_contact,
        self_motion=rec.self_motion,
        scene=np.asarray(exp.scene),
        experiment=np.asarray(exp.name),
    )
    m = jsonable(result["metrics"])
    doc = {
        "experiment": exp.name,
        "description": exp.description,
        "scene": exp.scene,
        "pass": m.pop("pass"),
        "bounds": bounds_text(exp.kind, exp.bounds),
        "metrics": m,
        "gains": {k: list(v) if isinstance(v, tuple) else v for k, v in exp.gains.items()},
        "duration_s": exp.duration,
        "coulomb_scale": exp.coulomb_scale,
        "engine": result["engine"],
        "solver": result.get("solver", "default"),
        "compile_s": result["compile_s"],
        "run_s": result["run_s"],
        "program": result.get("program"),
        "device": str(jax.devices()[0]),
    }
    from objimp_jax.experiments.plots import plot_experiment

    figure = io.BytesIO()
    plot_experiment(exp, rec, result["metrics"], figure, result["scene"].nominal.grasps)
    outputs.write_files(
        out_dir,
        {
            "trajectory.npz": traj.getvalue(),
            "metrics.json": (json.dumps(doc, indent=2) + "\n").encode(),
            f"{exp.name}.png": figure.getvalue(),
        },
    )
