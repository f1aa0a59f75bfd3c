"""The Python API: what a notebook needs, in one place.

Every name here is also an attribute of the package (``import objimp_jax as oj;
oj.run(...)``), imported on first use, so ``import objimp_jax`` alone still imports no JAX.
Call :func:`configure_jax` first, as the command line does (CPU scheduler flag, x64
available, full-precision float32 matrix products).

Example (the README's, executed by ``tests/test_api.py``)::

    import objimp_jax as oj

    oj.configure_jax("cpu")
    exp = oj.experiment("fig4", duration=0.25, move={"dp": (0.0, 0.0, -0.015), "t0": 0.05, "T": 0.15})
    scene = oj.load_scene(exp.scene)
    gains = oj.make_gains(scene, kp=(1500.0, 1600.0), kv=20.0)
    one = oj.run(exp)                               # one world on MJX, float64
    ref = oj.run(exp, engine="c")                   # the same on the MuJoCo C engine
    batch = oj.run_batch(exp, [{"kv": 15.0}, {"kv": 25.0}], object_mass_scale=[1.0, 1.1])
    print(one["metrics"]["pos_err_max_m"], batch["pass"])

Shapes: ``run(...)["rollout"].records`` holds one record per arm tick (leading axis T);
``run_batch`` returns one row per world (leading axis B) of every metric of
:func:`objimp_jax.metrics.rollout_metrics`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from objimp_jax import API_NAMES
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import batched, paper, reproduce
from objimp_jax.experiments.config import load_gains_file
from objimp_jax.params import Gains
from objimp_jax.plant import Scene
from objimp_jax.plant import load_scene as _load_scene
from objimp_jax.records import Rollout
from objimp_jax.runtime import precision as _precision

__all__ = list(API_NAMES)


def experiment_names() -> tuple[str, ...]:
    """Names of the shipped experiments (the paper's three first)."""
    return tuple(paper.EXPERIMENTS)


def experiment(name: str, **changes: Any) -> paper.Experiment:
    """The shipped experiment ``name``, with fields replaced by ``changes`` (``duration``
    in s, ``gains`` or ``move`` dicts merged into the experiment's own; a contact
    experiment's changed ``force`` is the force its bounds judge).

    Raises:
      ObjimpError: an unknown experiment or field.
    """
    exp = paper.get(name)
    fields = {f.name for f in dataclasses.fields(exp)}
    for k in changes:
        if k not in fields:
            raise ObjimpError(f"experiment {name!r}: unknown field {k!r}; known: {', '.join(sorted(fields))}")
    for k in ("gains", "move"):
        if k in changes:
            changes[k] = {**getattr(exp, k), **changes[k]}
    out = dataclasses.replace(exp, **changes)
    return out if "bounds" in changes else paper.force_judged(out)


def load_scene(name: str, **kwargs: Any) -> Scene:
    """The shipped scene ``name`` (see ``scenes/README.md``); ``kwargs`` are those of
    :func:`objimp_jax.plant.load_scene`, with its defaults: ``coulomb_scale`` 0 (the arms'
    Coulomb friction off, as the reproductions run) and ``arm_model`` "auto"."""
    return _load_scene(name, **kwargs)


def make_gains(scene: Scene, **kwargs: Any) -> Gains:
    """Validated gains for the scene's grasp set; ``kwargs`` are those of
    :func:`objimp_jax.params.make_gains`, with its defaults (the paper's experiment 1,
    ``dtype`` float32)."""
    from objimp_jax.params import make_gains as _make

    return _make(scene.nominal.grasps, **kwargs)


def load_gains(path: str) -> dict[str, Any]:
    """The ``[gains]`` table of a gains file (``tuned_gains.toml`` of ``objimp tune``), as
    keyword arguments for :func:`make_gains`, :func:`run` and :func:`run_batch`."""
    return load_gains_file(path)


def _exp(e: str | paper.Experiment) -> paper.Experiment:
    return paper.get(e) if isinstance(e, str) else e


def run(
    exp: str | paper.Experiment,
    gains: dict[str, Any] | None = None,
    engine: str = "mjx",
    precision: str = "float64",
    coulomb_scale: float | None = None,
) -> dict[str, Any]:
    """One closed-loop world of ``exp`` on MJX (``engine="mjx"``) or the MuJoCo C engine
    (``"c"``), the experiment's gains with ``gains`` on top.

    Returns a dict: ``rollout`` (:class:`objimp_jax.records.Rollout`), ``metrics`` (the
    paper's bounds, numpy, with ``pass``), ``scene``, ``experiment``, ``compile_s``,
    ``run_s``. The compiled rollout is reused by later calls of the same shape.
    """
    with _precision(precision) as dtype:
        return reproduce.run_experiment(_exp(exp), engine=engine, dtype=dtype, coulomb_scale=coulomb_scale, gains=gains)


def run_batch(
    exp: str | paper.Experiment,
    gains: list[dict[str, Any]],
    object_mass_scale: Any = None,
    precision: str = "float32",
) -> dict[str, np.ndarray]:
    """One batched MJX rollout: world ``b`` runs the experiment's gains with ``gains[b]``
    on top, on the nominal plant with its object's mass times ``object_mass_scale[b]``.

    Returns per-world metrics (leading axis B), the bounds' ``pass_*`` flags and ``pass``.
    """
    if not gains:
        raise ObjimpError("run_batch: gains is empty (one dict of gain overrides per world)")
    if object_mass_scale is not None and len(object_mass_scale) != len(gains):
        raise ObjimpError(f"run_batch: {len(object_mass_scale)} object mass factors for {len(gains)} worlds")
    with _precision(precision) as dtype:
        return batched.Runner(_exp(exp), dtype).run_gains(list(gains), object_mass_scale)


def paper_metrics(exp: str | paper.Experiment, rollout: Rollout, scene: Scene) -> dict[str, Any]:
    """The paper's bounds of one rollout (:func:`objimp_jax.metrics.rollout_metrics`), numpy."""
    return reproduce.experiment_metrics(_exp(exp), rollout, scene.nominal.grasps)


def render_run(run_or_trajectory: dict[str, Any] | str, out: str, **options: Any) -> dict[str, Any]:
    """Draw a run with MuJoCo's renderer into ``out`` (``.mp4``, ``.gif``, or ``.png`` for
    one still): ``run_or_trajectory`` is what :func:`run` returns or the path of a
    ``trajectory.npz``; ``options`` those of :func:`objimp_jax.render.render` (``fps``,
    ``width``, ``height``, ``speed``, ``at``, ``force_scale``). Returns the frames drawn, the
    time per frame and the file's size."""
    from objimp_jax import render as _render

    if isinstance(run_or_trajectory, dict):
        r = run_or_trajectory
        traj = _render.trajectory_of(r["scene"].name, r["rollout"].records, r["experiment"].name)
    else:
        traj = _render.load_trajectory(run_or_trajectory)
    return _render.render(traj, out, **{"label": traj.experiment, **options})
