"""``objimp tune CONFIG --gradient-check --out DIR``: whether the forward-mode gradient of a
tune's objective can be trusted on its problem, before a tune spends compute on it.

At the config's start gains and on its training worlds (the same programs, worlds and noise
keys as the tune): each tuned parameter's derivative of the tune's objective (the mean or
CVaR over worlds of the config's objective) by
``jax.jacfwd`` against central differences at the steps :data:`STEPS` in log gain, and the
objective along the normalised descent direction, −g/|g|, at :data:`LINE` against its
first-order prediction J₀ − s|g|. Through a smooth closed loop the differences converge on
the tangent as the step shrinks; through a contact or a peak that switches worlds, the
tangent describes a neighbourhood far smaller than any step a tune takes, and the line
shows whether the descent direction still descends at a tune's step sizes.
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import time
from typing import Any

import jax
import numpy as np

from objimp_jax import outputs, runtime
from objimp_jax.experiments import tables
from objimp_jax.tuning import objective, search, tune
from objimp_jax.tuning.config import TuneConfig

STEPS = (0.1, 0.01, 0.001)  # central-difference half-steps, in log gain
LINE = (0.01, 0.03, 0.1, 0.3)  # steps along the normalised descent direction, in log gain
AGREE = 0.05  # agrees: a difference within 5 % of the derivative, or of 1 % of |g| where that is larger
FILES = ("gradient_check.json", "gradient_check.md")


def _thetas(theta0: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The central-difference points (P, len(STEPS), 2, P) and the line's points (len(LINE), P)."""
    p = theta0.size
    e = np.eye(p)
    fd = np.stack([np.stack([np.stack([theta0 + h * e[j], theta0 - h * e[j]]) for h in STEPS]) for j in range(p)])
    norm = float(np.linalg.norm(g))
    d = -g / norm if norm > 0 else np.zeros_like(g)
    return fd, np.stack([theta0 + s * d for s in LINE])


def check(cfg: TuneConfig, log: Any = print) -> dict[str, Any]:
    """The gradient check of ``cfg`` (see the module docstring) as a report."""
    t0 = time.perf_counter()
    with runtime.precision(cfg.mc.common.precision) as dtype:
        su = tune.setup(cfg, dtype)
        prob = su.problem
        n = cfg.n_train
        worlds = su.batch(range(n), cfg.mc)
        log(f"gradient check: {cfg.mc.common.experiment}, {n} training worlds, {su.space.size} parameters")
        r = prob.value_and_jacobian(su.theta0, worlds)
        w = np.asarray(objective.robust_weights(np.asarray(r["J"], float), prob.spec.robust, prob.spec.cvar_alpha))
        J0, g = search.robust_np(r["J"], prob.spec), w @ np.asarray(r["jac"], float)  # the tune's objective, gradient
        fd_pts, line_pts = _thetas(np.asarray(su.theta0), g)
        pts = np.concatenate([fd_pts.reshape(-1, g.size), line_pts])
        log(f"gradient check: {len(pts)} gain sets x {n} worlds")
        # The tune's chunk, so that its compiled evaluation program serves here too.
        J = search.search(prob, pts, worlds, n, tune.chunk_of(cfg, su))["objectives"]
    n_fd = fd_pts.shape[0] * fd_pts.shape[1] * 2
    J_fd = J[:n_fd].reshape(fd_pts.shape[:3])
    fd = (J_fd[..., 0] - J_fd[..., 1]) / (2 * np.asarray(STEPS))  # (P, steps)
    gnorm = float(np.linalg.norm(g))
    scale = np.maximum(np.abs(g), 0.01 * gnorm)[:, None]
    rel = np.abs(fd - g[:, None]) / np.where(scale > 0, scale, 1.0)
    params = {
        label: {
            "tangent": float(g[j]),
            "central_differences": {f"{h:g}": float(fd[j, i]) for i, h in enumerate(STEPS)},
            "relative_difference": {f"{h:g}": float(rel[j, i]) for i, h in enumerate(STEPS)},
            "agrees_at": [f"{h:g}" for i, h in enumerate(STEPS) if rel[j, i] <= AGREE],
        }
        for j, label in enumerate(su.space.labels())
    }
    J_line = J[n_fd:]
    line = [
        {"step": s, "objective": float(J_line[i]), "predicted": J0 - s * gnorm, "change": float(J_line[i] - J0)}
        for i, s in enumerate(LINE)
    ]
    return {
        "experiment": cfg.mc.common.experiment,
        "duration_s": float(su.exp.duration),
        "precision": cfg.mc.common.precision,
        "n_worlds": n,
        "objective": J0,
        "gradient_norm": gnorm,
        "steps": list(STEPS),
        "agree_within": AGREE,
        "params": params,
        "line": line,
        "descends": [s["step"] for s in line if s["change"] < 0],
        "rollouts": prob.rollouts,
        "seconds": time.perf_counter() - t0,
        "compile_s": prob.compile_s,
        "device": str(jax.devices()[0]),
        "versions": tables.versions(),
        "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "date": time.strftime("%Y-%m-%d")},
        "config": cfg.raw,
    }


def markdown(doc: dict[str, Any], command: str) -> str:
    """The report as a page: one row per parameter, then the line."""
    steps = [f"{h:g}" for h in doc["steps"]]
    rows = [
        f"| `{k}` | {p['tangent']:.4g} | "
        + " | ".join(f"{p['central_differences'][h]:.4g} ({p['relative_difference'][h]:.2g})" for h in steps)
        + " |"
        for k, p in doc["params"].items()
    ]
    line = [
        f"| {s['step']:g} | {s['objective']:.6g} | {s['predicted']:.6g} | {s['change']:+.3g} |" for s in doc["line"]
    ]
    return "\n".join(
        [
            f"# Gradient check: {doc['experiment']}",
            "",
            f"`{command}`: {doc['duration_s']:g} s, {doc['precision']}, {doc['n_worlds']} training worlds; "
            f"objective {doc['objective']:.6g}, |g| = {doc['gradient_norm']:.4g}; {doc['rollouts']} world rollouts "
            f"in {doc['seconds']:.0f} s ({doc['compile_s']:.0f} s compiling) on {doc['device']}, host of "
            f"{doc['host']['cpus']} CPUs ({doc['versions'].get('host_cpu', doc['host']['machine'])}), "
            f"{doc['host']['date']}; jax "
            f"{doc['versions'].get('jax')}, mujoco-mjx {doc['versions'].get('mujoco-mjx')}.",
            "",
            "## The tangent against central differences (half-step h in log gain; relative difference in brackets)",
            "",
            "| parameter | forward mode | " + " | ".join(f"h = {h}" for h in steps) + " |",
            "| --- | ---: | " + " | ".join("---:" for _ in steps) + " |",
            *rows,
            "",
            "## Along the descent direction −g/|g|",
            "",
            "| step | objective | first-order prediction | change |",
            "| ---: | ---: | ---: | ---: |",
            *line,
            "",
        ]
    )


def main(cfg: TuneConfig, out: str | pathlib.Path, command: str) -> dict[str, Any]:
    """Check ``out`` first, run :func:`check`, write :data:`FILES` into it."""
    out = outputs.check_output_dir(out, "gradient-check")
    doc = check(cfg)
    text = json.dumps(tables.jsonable(doc), indent=1) + "\n"
    outputs.write_files(out, {FILES[0]: text.encode(), FILES[1]: markdown(doc, command).encode()})
    return doc
