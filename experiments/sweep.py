"""``objimp sweep CONFIG --out DIR``: a grid (or zip) of gains and plant parameters, run as
batched MJX rollouts of one experiment.

Configurations that differ in a static axis (control periods, durations) or ``variant``
are grouped (:func:`groups`): each group runs as its own batched rollout, in chunks of its
own (groups with equal periods and horizon share one compilation).

Outputs in DIR: ``results.csv`` and, where pyarrow is installed, ``results.parquet``
(one row per configuration: its parameters, a vector gain as one numeric column per
component, every metric, a ``pass_*`` column per bound and ``pass``), ``sweep.json``
(config and axes as given, versions, timings), ``sweep.png`` (a heat map for two swept
axes, lines for one; each panel marks its bound and pass fraction) and ``chunks/`` (the
resumable per-chunk results; a rerun with the same config loads them instead of running
again).
"""

from __future__ import annotations

import pathlib
import time
from typing import Any

import numpy as np

from objimp_jax import outputs, progress, runtime
from objimp_jax.experiments import batched, chunks, tables
from objimp_jax.experiments.config import (
    GAIN_KEYS,
    STATIC_KEYS,
    SweepConfig,
    experiment_of,
    fingerprint,
    solver_caveat,
    static_signature,
    timing_of,
)


def run_sweep(cfg: SweepConfig, out: str | pathlib.Path, force: bool = False) -> dict[str, Any]:
    """Run the sweep ``cfg`` into ``out`` (resuming from its chunks); the ``sweep.json``
    document. ``out`` is checked first (:func:`objimp_jax.outputs.check_output_dir`)."""
    out = outputs.check_output_dir(out, "sweep")
    with runtime.precision(cfg.common.precision) as dtype:
        return _run(cfg, out, force, dtype)


def groups(configs: list[dict[str, Any]]) -> dict[tuple, list[int]]:
    """Configuration indices by static signature, in order of first appearance."""
    out: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        out.setdefault(static_signature(c), []).append(i)
    return out


def group_chunks(configs: list[dict[str, Any]], chunk: int) -> list[np.ndarray]:
    """Padded chunks (see :func:`objimp_jax.experiments.chunks.padded_chunks`) that never mix groups."""
    out = []
    for members in groups(configs).values():
        m = np.asarray(members)
        out += [m[idx] for idx in chunks.padded_chunks(len(m), chunk)]  # one shape: one compilation
    return out


def _run(cfg: SweepConfig, out: pathlib.Path, force: bool, dtype: Any) -> dict[str, Any]:
    """Run every configuration of ``cfg`` (resuming from ``out``); returns the ``sweep.json``
    document with ``n_pass`` added."""
    t_start = time.perf_counter()
    out = pathlib.Path(out)
    exp = experiment_of(cfg.common)
    configs = cfg.configurations()
    fp = fingerprint(cfg.raw)
    runners: dict[tuple, batched.Runner] = {}

    def runner_for(c: dict[str, Any]) -> batched.Runner:
        sig = tuple((k, v) for k, v in static_signature(c) if k in STATIC_KEYS)
        if sig not in runners:
            o = dict(sig)
            runners[sig] = batched.Runner(experiment_of(cfg.common, o), dtype, timing_of(cfg.common, o))
        return runners[sig]

    def run_chunk(idx: np.ndarray) -> dict[str, np.ndarray]:
        runner = runner_for(configs[idx[0]])
        gains = [{k: v for k, v in configs[i].items() if k in GAIN_KEYS} for i in idx]
        scale = [configs[i].get("object_mass_scale", 1.0) for i in idx]
        return runner.run_gains(gains, scale, seeds=idx)

    for c in configs:  # every group's runner before any chunk: the chunk size fits the longest horizon
        runner_for(c)
    per_world = max(r.world_bytes for r in runners.values())
    chunk = batched.chunk_size(cfg.common.chunk, max(len(m) for m in groups(configs).values()), per_world)
    grouped = group_chunks(configs, chunk)
    chunks.prepare_dir(out, cfg.raw, fp, force, job="sweep")  # after every refusal: a refused run leaves DIR as it was
    if note := solver_caveat(cfg.common):
        progress.write(f"sweep: {note}")
    res, timing = chunks.run_chunks(out, len(configs), chunk, run_chunk, "sweep", chunks=grouped)
    cols = tables.flat_columns(res)
    tables.write_results(out, configs, cols, next(iter(runners.values())).scene.nominal.grasps)
    n_pass = int(np.sum(cols["pass"]))
    doc = {
        "experiment": exp.name,
        "scene": exp.scene,
        "duration_s": exp.duration,
        "move": exp.move,
        "combine": cfg.combine,
        "axes": {k: list(v) for k, v in cfg.axes.items()},
        "n_configurations": len(configs),
        "n_pass": n_pass,
        "n_diverged": int(np.sum(cols["diverged"])),
        "fingerprint": fp,
        "config": cfg.raw,
        "versions": tables.versions(),
        "timings": {
            **timing,
            "compile_s": sum(r.compile_s for r in runners.values()),
            "groups": len(groups(configs)),
            "total_s": time.perf_counter() - t_start,
        },
        "physics_steps": [r.n_windows * r.timing.arm_every for r in runners.values()],
        "programs": [rec for r in runners.values() for rec in r.records],
    }
    outputs.write_text(out / "sweep.json", _dumps(doc))
    plot_sweep(cfg, exp.kind, cols, out / "sweep.png", exp.bounds)
    return doc


def _dumps(doc: dict[str, Any]) -> str:
    import json

    return json.dumps(tables.jsonable(doc), indent=2) + "\n"


def _label(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_label(x) for x in v) + ")"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def headline(kind: str, cols: dict[str, np.ndarray], bounds: Any = None) -> list[tuple[str, np.ndarray, float | None]]:
    """The metrics worth a plot: (name, per-world value, bound) under ``bounds`` (a
    :class:`objimp_jax.metrics.Bounds`, the paper's by default; ``None``: not bounded)."""
    from objimp_jax import metrics

    b = metrics.PAPER_BOUNDS if bounds is None else bounds

    def peak(prefix: str) -> np.ndarray:
        return np.max(np.stack([cols[f"{prefix}_{a}"] for a in tables.AXES]), axis=0)

    # Redundant arms (their self-motion columns): the peak posture error beside the bar's.
    own = []
    if "posture_err_max_rad" in cols:
        own = [("peak posture error (rad)", cols["posture_err_max_rad"], b.posture_err)]
    if kind == "free":
        return [
            ("peak position error (m)", peak("pos_err_max_m"), b.pos_err),
            ("peak internal force (N)", peak("int_force_max_N"), b.int_force),
            *own,
        ]
    return [
        ("peak contact force error (N)", cols["contact_force_err_max_N"], b.force_tol),
        ("peak internal force (N)", peak("int_force_max_N"), b.int_force),
        *own,
    ]


def plot_sweep(
    cfg: SweepConfig, kind: str, cols: dict[str, np.ndarray], path: pathlib.Path, bounds: Any = None
) -> None:
    """``sweep.png``: :func:`sweep_figure`, written atomically."""
    from objimp_jax.experiments.plots import figure_png

    outputs.write_bytes(path, figure_png(sweep_figure(cfg, kind, cols, bounds), dpi=110))


def sweep_figure(cfg: SweepConfig, kind: str, cols: dict[str, np.ndarray], bounds: Any = None) -> Any:
    """Each headline metric over the swept axes (a heat map for a grid of two, lines
    otherwise). Each panel marks its bound (a dashed line; on a heat map a line on the
    colour bar and ✓/✗ per cell) and the fraction of configurations that meet it."""
    import matplotlib.pyplot as plt

    from objimp_jax.experiments.plots import mark_bound, passes

    heads = headline(kind, cols, bounds)
    names = list(cfg.axes)
    fig, axs = plt.subplots(1, len(heads), figsize=(5.5 * len(heads), 4.2), squeeze=False)
    for ax, (title, v, bound) in zip(axs[0], heads, strict=True):
        ok = passes(v, bound, "<", cols["diverged"]) if bound is not None else cols["pass"].astype(bool)
        if len(names) == 2 and cfg.combine == "grid":
            a, b = cfg.axes[names[0]], cfg.axes[names[1]]
            grid = np.asarray(v, float).reshape(len(a), len(b))
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            bar = fig.colorbar(im, ax=ax)
            ax.set_xticks(range(len(b)), [_label(x) for x in b], rotation=30, fontsize=7)
            ax.set_yticks(range(len(a)), [_label(x) for x in a], fontsize=7)
            ax.set_xlabel(names[1])
            ax.set_ylabel(names[0])
            for i, j in np.ndindex(grid.shape):
                ax.text(j, i, "✓" if ok.reshape(grid.shape)[i, j] else "✗", ha="center", va="center", color="w")
            if bound is not None:
                lo, hi = np.nanmin(grid), np.nanmax(grid)
                if lo <= bound <= hi:
                    bar.ax.axhline(bound, color="tab:red", ls="--", lw=1.5)
                title += f" (bound < {bound:g}, pass {100 * np.mean(ok):.1f} %)"
        else:
            vals = cfg.axes[names[0]]
            scalar = len(names) == 1 and all(isinstance(x, float) for x in vals)
            x = np.asarray(vals, float) if scalar else np.arange(len(v))
            ax.plot(x, v, "-o", ms=3)
            ax.scatter(x[~ok], np.asarray(v)[~ok], color="r", zorder=3, label="fails this bound")
            if bound is not None:
                mark_bound(ax, bound, "<", fraction=float(np.mean(ok)), axis="y")
            ax.set_xlabel(names[0] if scalar else "configuration (results.csv row)")
            if not scalar and len(names) == 1:
                ax.set_xticks(x, [_label(t) for t in vals], rotation=30, fontsize=7)
            ax.set_yscale("log" if np.all(np.asarray(v) > 0) else "linear")
            ax.legend(fontsize=7)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig
