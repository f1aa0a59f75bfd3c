"""Figure 4 at the bench's settings (``fig4``: the whole run on this device, with its
metrics), and the solver check (``objimp bench --solver-check``): for every shipped
experiment, the metrics of MJX's default solver against those of each candidate setting
(:data:`objimp_jax.solvers.CANDIDATES`) and of a control, in float64 and float32, and the
setting each experiment should run with.

The check. Each experiment's nominal world runs with the default solver, with each
candidate, and twice more with the default solver and the stiffness and damping changed by
one part in a million up and down (the control: how far the metrics move for reasons that
are not the solver). Per metric the check writes the largest difference from the default
solver's value as a fraction of the metric's scale (its bound; :data:`SCALES`). A candidate
agrees where, in float64, every metric is within 1 % of its scale and every pass flag is
the same, and, in float32, every metric is within float32's own noise floor: the control's
largest difference times three (at least a few float32 roundings of the value and 1e-5
of the scale; :func:`noise_floor`). An experiment's setting
is the cheapest candidate that agrees (else the default).

Every (experiment, precision, setting) is a cell of its own, written as it is done into a
folder beside the output (``<out>.cells/``), so a stopped check resumes.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from objimp_jax import metrics, mjx_loop, outputs, runtime
from objimp_jax.bench.common import Setup, log, now
from objimp_jax.bench.mjx import Compiler
from objimp_jax.experiments import batched, paper, reproduce, tables
from objimp_jax.solvers import CANDIDATES, SOLVERS, solver_settings


def scales(b: metrics.Bounds = metrics.PAPER_BOUNDS) -> dict[str, tuple[float, str]]:
    """Metric -> (scale, what the scale is) under an experiment's bounds ``b``: differences
    are reported as fractions of it."""
    return {
        "pos_err_max_m": (b.pos_err, "bound"),
        "int_force_max_N": (b.int_force, "bound"),
        "int_moment_max_Nm": (b.int_moment, "bound"),
        "int_force_y_max_N": (b.int_force, "bound"),
        "int_force_grasp_line_max_N": (b.int_force, "bound"),
        "rot_err_max_rad": (1e-3, "1 mrad (the paper bounds no orientation error)"),
        "contact_force_err_max_N": (b.force_tol, "bound"),
        "contact_force_mean_N": (b.force_tol, "bound"),
        "t_first_contact_s": (1.7e-3, "one arm period"),
        "held_after_contact_s": (1.7e-3, "one arm period"),
    }


# The scales under the paper's bounds.
SCALES: dict[str, tuple[float, str]] = scales()
CONTROL = 1e-6  # relative change of the stiffness and damping in the control runs
F64_AGREE = 0.01  # of the scale
F32_ROUNDINGS = 8  # float32 roundings of a metric's value that count as noise at least
# The control's largest difference is the largest of two draws of float32's noise; a
# candidate that differs by rounding alone is one more draw, and exceeds the largest of two
# by this factor rarely (about 1 in 20 for normal noise). And at least F32_MIN of the scale:
# a metric read at start-up, before the control's change has acted, is not moved by the
# control at all, while any other arithmetic moves it by rounding (float32's wrist readings
# of the held bar already vary by 0.14 N step to step: BENCHMARKS.md, "Precision").
F32_FLOOR_FACTOR = 3.0
F32_MIN = 1e-5


def _scaled(v: Any, f: float) -> Any:
    return tuple(f * x for x in v) if isinstance(v, tuple | list) else f * v


def control_gains(exp: paper.Experiment, sign: int) -> dict[str, Any]:
    """The experiment's stiffness and damping times ``1 + sign * CONTROL``."""
    f = 1.0 + sign * CONTROL
    return {"kp": _scaled(exp.gains["kp"], f), "kv": _scaled(exp.gains["kv"], f)}


def run_cell(name: str, precision: str, setting: str) -> dict[str, Any]:
    """The nominal world of experiment ``name`` with solver ``setting`` (with the default,
    also the two control worlds), as JSON-able metrics."""
    with runtime.precision(precision) as dtype:
        exp = dataclasses.replace(paper.get(name), solver=setting)
        runner = batched.Runner(exp, dtype)
        gains = [{}] + ([control_gains(exp, +1), control_gains(exp, -1)] if setting == "default" else [])
        t0 = now()
        res = runner.run_gains(gains)
        wall = now() - t0
        worlds = [{k: np.asarray(v[i]).tolist() for k, v in res.items()} for i in range(len(gains))]
        return {
            "experiment": name,
            "precision": precision,
            "setting": setting,
            "solver": solver_settings(runner.mx),
            "compile_s": runner.compile_s,
            "run_s": wall - runner.compile_s,
            "nominal": worlds[0],
            "controls": worlds[1:],
        }


def differences(
    ref: dict[str, Any], new: dict[str, Any], scale_of: dict[str, tuple[float, str]] | None = None
) -> dict[str, float]:
    """Per metric of ``scale_of`` (:data:`SCALES` by default): the largest |new - ref| over
    its components, over its scale."""
    out = {}
    for k, (scale, _) in (SCALES if scale_of is None else scale_of).items():
        if k in ref and k in new:
            a, b = np.asarray(ref[k], float), np.asarray(new[k], float)
            d = np.abs(b - a)
            out[k] = float(np.max(np.where(np.isfinite(d), d, np.inf))) / scale
    return out


def same_flags(ref: dict[str, Any], new: dict[str, Any]) -> bool:
    return all(bool(ref[k]) == bool(new[k]) for k in ref if k.startswith("pass") or k == "diverged")


def noise_floor(default: dict[str, Any], scale_of: dict[str, tuple[float, str]] | None = None) -> dict[str, float]:
    """Per metric: :data:`F32_FLOOR_FACTOR` times the control's largest difference from the
    default (over its scale), and at least :data:`F32_ROUNDINGS` float32 roundings of the
    metric's value and :data:`F32_MIN` of its scale."""
    sc = SCALES if scale_of is None else scale_of
    ref = default["nominal"]
    floor = {k: 0.0 for k in differences(ref, ref, sc)}
    for c in default["controls"]:
        for k, v in differences(ref, c, sc).items():
            floor[k] = max(floor[k], v)
    for k in floor:
        value = float(np.max(np.abs(np.asarray(ref[k], float))))
        rounding = F32_ROUNDINGS * float(np.finfo(np.float32).eps) * value / sc[k][0]
        floor[k] = max(F32_FLOOR_FACTOR * floor[k], rounding, F32_MIN)
    return floor


def verdicts(cells: dict[tuple[str, str, str], dict[str, Any]], name: str) -> dict[str, Any]:
    """For one experiment: each candidate's differences (as fractions of the scales under
    the experiment's bounds), whether it agrees, and the setting."""
    sc = scales(paper.get(name).bounds)
    out: dict[str, Any] = {"candidates": {}, "noise_floor_float32": None, "setting": "default"}
    if sc != SCALES:
        out["scales"] = {k: v[0] for k, v in sc.items()}
    d32 = cells.get((name, "float32", "default"))
    floor = noise_floor(d32, sc) if d32 else None
    out["noise_floor_float32"] = floor
    d64 = cells.get((name, "float64", "default"))
    out["control_float64"] = None
    if d64:
        ref = d64["nominal"]
        out["control_float64"] = {
            k: max((differences(ref, c, sc)[k] for c in d64["controls"]), default=0.0)
            for k in differences(ref, ref, sc)
        }
    for s in CANDIDATES:
        v: dict[str, Any] = {}
        for prec in ("float64", "float32"):
            ref, new = cells.get((name, prec, "default")), cells.get((name, prec, s))
            if ref is None or new is None:
                continue
            diff = differences(ref["nominal"], new["nominal"], sc)
            v[prec] = {"max_difference_over_scale": diff, "same_pass_flags": same_flags(ref["nominal"], new["nominal"]),
                       "run_s": new["run_s"], "default_run_s": ref["run_s"]}  # fmt: skip
        ok64 = (
            "float64" in v
            and v["float64"]["same_pass_flags"]
            and all(x <= F64_AGREE for x in v["float64"]["max_difference_over_scale"].values())
        )
        ok32 = (
            "float32" in v
            and floor is not None
            and all(x <= floor[k] for k, x in v["float32"]["max_difference_over_scale"].items())
        )
        v["agrees_float64"], v["agrees_float32"] = bool(ok64), bool(ok32)
        v["agrees"] = bool(ok64 and ok32)
        out["candidates"][s] = v
    for s in CANDIDATES:
        if out["candidates"][s]["agrees"]:
            out["setting"] = s
            break
    return out


def solver_check(
    out: pathlib.Path | None,
    experiments: Sequence[str] | None = None,
    precisions: Sequence[str] = ("float64", "float32"),
    settings: Sequence[str] = ("default", *CANDIDATES),
    all_candidates: bool = False,
    run: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the cells and return the check's document (see the module docstring).

    Candidates run cheapest first, float64 before float32. Unless ``all_candidates``, an
    experiment stops at its first candidate that agrees in both precisions (a costlier one
    cannot become its setting), and a candidate that disagrees in float64 does not run in
    float32 (it cannot agree); the skipped cells are listed in the document."""
    names = list(experiments or paper.EXPERIMENTS)
    for s in settings:
        if s not in SOLVERS:
            raise ValueError(f"unknown solver setting {s!r}")
    folder = None if out is None else out.with_suffix(".cells")
    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    skipped: dict[str, str] = {}

    def cell(name: str, prec: str, s: str) -> None:
        path = None if folder is None else folder / f"{name}_{prec}_{s}.json"
        if path is not None and path.exists():
            cells[(name, prec, s)] = json.loads(path.read_text())
            return
        if not run:
            skipped[f"{name}/{prec}/{s}"] = "not run (the check's document written from the cells done)"
            return
        log(f"solver check: {name}, {prec}, {s}")
        c = run_cell(name, prec, s)
        log(f"  compile {c['compile_s']:.1f} s, run {c['run_s']:.1f} s, pass {c['nominal']['pass']}")
        cells[(name, prec, s)] = c
        if path is not None:
            outputs.write_text(path, json.dumps(tables.jsonable(c), indent=1) + "\n")

    for prec in precisions:
        for name in names:
            cell(name, prec, "default")
    settled: set[str] = set()
    for s in (x for x in settings if x != "default"):
        for name in names:
            if name in settled:
                skipped[f"{name}/{s}"] = "a cheaper setting agrees"
                continue
            for prec in precisions:
                if (
                    not all_candidates
                    and prec != precisions[0]
                    and not verdicts(cells, name)["candidates"][s].get(f"agrees_{precisions[0]}", False)
                ):
                    skipped[f"{name}/{prec}/{s}"] = f"disagrees in {precisions[0]}"
                    continue
                cell(name, prec, s)
            if not all_candidates and verdicts(cells, name)["candidates"][s]["agrees"]:
                settled.add(name)
    per_exp = {n: verdicts(cells, n) for n in names}
    return {
        "criteria": {
            "float64": f"every metric within {F64_AGREE:.0%} of its scale and the same pass flags",
            "float32": f"every metric within {F32_FLOOR_FACTOR:g} times the control's largest difference (stiffness "
            f"and damping times 1 +/- {CONTROL:g}), at least {F32_ROUNDINGS} float32 roundings of its value "
            f"and {F32_MIN:g} of its scale",
            "scales": {k: {"scale": v[0], "is": v[1]} for k, v in SCALES.items()},
            "scales_note": "the paper's bounds; an experiment with bounds of its own lists its scales",
            "setting": "the cheapest candidate that agrees in both precisions, else the default",
            "candidates_cheapest_first": list(CANDIDATES),
        },
        "experiments": per_exp,
        "settings": {n: per_exp[n]["setting"] for n in names},
        "not_run": skipped,
        "cells": {"/".join(k): v for k, v in cells.items()},
    }


def markdown(doc: dict[str, Any]) -> str:
    """The check as a table: per experiment and candidate, the largest difference over any
    metric (float64, float32 against the noise floor), and the chosen setting."""
    lines = ["| experiment | setting | " + " | ".join(f"{s} f64 / f32 (floor)" for s in CANDIDATES) + " |",
             "| --- | --- | " + " | ".join("---" for _ in CANDIDATES) + " |"]  # fmt: skip
    for name, e in doc["experiments"].items():
        row = [name, f"**{e['setting']}**"]
        floor = e.get("noise_floor_float32") or {}
        for s in CANDIDATES:
            v = e["candidates"].get(s, {})
            if "float64" not in v:  # not run: a cheaper setting agrees, or the check was stopped
                row.append("–")
                continue
            f64 = v.get("float64", {}).get("max_difference_over_scale", {})
            f32 = v.get("float32", {}).get("max_difference_over_scale", {})
            worst64 = max(f64.values(), default=float("nan"))
            fl = max(floor.values(), default=float("nan"))
            mark = "✓" if v.get("agrees") else "✗"
            if f32:
                worst32 = max(f32.values())
                row.append(f"{mark} {worst64:.1e} / {worst32:.1e} ({fl:.1e})")
            else:  # not run in float32: it disagrees in float64
                row.append(f"{mark} {worst64:.1e} / –")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


class Fig4Bench:
    """The whole figure-4 run (one world) at the bench's precision and solver settings."""

    def __init__(self, setup: Setup, compiler: Compiler):
        self.setup = setup
        exp, scene, timing = setup.exp, setup.scene, setup.timing
        n_windows = round(exp.duration / (timing.arm_every * scene.dt))
        fn = mjx_loop.make_mjx_rollout(scene, timing, n_windows)
        self.prog = compiler.add("figure 4 (whole run)", fn, (setup.mx, setup.d0, setup.ctrl, setup.task))

    def measure(self) -> dict[str, Any]:
        p = self.prog
        t = now()
        out = jax.block_until_ready(p.compiled(*p.args))
        run_s = now() - t
        p.compiled = None
        return {
            "solver": solver_settings(self.setup.mx),
            "precision": str(np.dtype(self.setup.dtype)),
            "lower_s": p.lower_s,
            "compile_s": p.compile_s,
            "run_s": run_s,
            "metrics": reproduce.jsonable(reproduce.experiment_metrics(self.setup.exp, out)),
        }
