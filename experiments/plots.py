"""Figures in the manner of the paper's figures 4 and 5, and how every figure marks a bound.

Each panel a bound applies to shows it (a line at the bound, :func:`mark_bound`) and how
many pass it there: for the worlds of a Monte Carlo CDF or the configurations of a sweep,
the pass fraction (``pass 87.5 %``); for one run, its peak and verdict.
"""

from __future__ import annotations

import io
import pathlib
from typing import Any, BinaryIO

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from objimp_jax import metrics


# Metric (a results column, or its name before ``_x``/``_y``/``_z``) -> (bound, sense): the
# metric passes where it is below the bound ("<") or at least the bound (">="), as
# objimp_jax.metrics sets the pass flags.
def metric_bounds(b: metrics.Bounds = metrics.PAPER_BOUNDS) -> dict[str, tuple[float, str]]:
    """Each bounded metric's ``(bound, sense)`` under the bounds ``b`` (the paper's by default)."""
    limits = zip(metrics.SELF_MOTION_METRICS, b.self_motion_limits, strict=True)
    own = {name: (bound, "<") for name, bound in limits if bound is not None}
    return {
        "pos_err_max_m": (b.pos_err, "<"),
        "int_force_max_N": (b.int_force, "<"),
        "int_force_y_max_N": (b.int_force, "<"),
        "int_force_grasp_line_max_N": (b.int_force, "<"),
        "int_moment_max_Nm": (b.int_moment, "<"),
        "contact_force_err_max_N": (b.force_tol, "<"),
        "held_after_contact_s": (b.hold_after_contact, ">="),
        **own,
    }


METRIC_BOUNDS: dict[str, tuple[float, str]] = metric_bounds()


def bound_of(column: str, bounds: metrics.Bounds = metrics.PAPER_BOUNDS) -> tuple[float, str] | None:
    """``(bound, sense)`` of a results column (``pos_err_max_m_z`` ...) under ``bounds``,
    ``None`` without one."""
    mb = metric_bounds(bounds)
    if column[-2:] in ("_x", "_y", "_z") and column[:-2] in mb:
        return mb[column[:-2]]
    return mb.get(column)


def passes(values: Any, bound: float, sense: str, diverged: Any = None) -> np.ndarray:
    """Per entry whether ``values`` meet the bound (a NaN or a diverged world does not)."""
    v = np.asarray(values, float)
    ok = v < bound if sense == "<" else v >= bound
    ok &= np.isfinite(v)
    return ok & ~np.asarray(diverged, bool) if diverged is not None else ok


def mark_bound(
    ax: Any,
    bound: float,
    sense: str,
    fraction: float | None = None,
    axis: str = "x",
    verdict: str | None = None,
    label: str | None = None,
) -> None:
    """Mark ``bound`` on a panel: a red dashed line (vertical for ``axis="x"``, in the
    legend as ``label``) and, in the panel's corner, the pass fraction (``pass 87.5 %``) or a
    one-run ``verdict``."""
    line = ax.axvline if axis == "x" else ax.axhline
    line(bound, color="tab:red", ls="--", lw=1.0, label=label or f"bound {sense} {bound:g}")
    text = verdict if verdict is not None else f"pass {100 * fraction:.1f} %"
    ax.text(0.98, 0.04, text, transform=ax.transAxes, ha="right", va="bottom", fontsize=8, color="tab:red",
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "tab:red", "alpha": 0.8})  # fmt: skip


def figure_png(fig: Any, dpi: int = 100) -> bytes:
    """A figure as PNG bytes (then closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def _verdict(peak: float, ok: Any, unit: str) -> str:
    return f"peak {peak:.3g} {unit}: {'pass' if bool(ok) else 'FAIL'}"


def _squeeze(rec: Any, grasps: Any) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per hand with a commanded internal force: ``(hand, measured, commanded)`` (T,) each,
    the true and the commanded internal force along the commanded one's direction, N."""
    cmd = np.asarray(metrics.commanded_internal_series(rec, grasps))[..., :3]  # (T, k, 3)
    true = np.asarray(metrics.internal_series(rec, grasps, error=False))[..., :3]
    out = []
    for i in range(cmd.shape[1]):
        size = np.linalg.norm(cmd[:, i], axis=1)
        if size.max() > 1e-9:
            u = cmd[:, i] / np.maximum(size, 1e-12)[:, None]
            out.append((i, np.einsum("tj,tj->t", true[:, i], u), size))
    return out


def plot_experiment(exp: Any, rec: Any, m: dict[str, Any], path: pathlib.Path | BinaryIO, grasps: Any = None) -> None:
    """:func:`experiment_figure` as a PNG into ``path`` (a file name or a binary stream)."""
    fig = experiment_figure(exp, rec, m, grasps)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def experiment_figure(exp: Any, rec: Any, m: dict[str, Any], grasps: Any = None) -> Any:
    """Position and command, position error (free motion), or the contact force against its
    command and the bar's height (contact); then the internal force along the line joining
    the grasps (world Y on the PUMA bar, X on ALOHA's) and along the world axes. The panels
    with a bound mark it (the experiment's bounds) with the run's peak and verdict. The internal force is the metric's
    (:func:`objimp_jax.metrics.internal_series` with the scene's ``grasps``): its error from
    the commanded internal force; where one is commanded, a fourth panel shows the squeeze
    itself against its command."""
    b = getattr(exp, "bounds", metrics.PAPER_BOUNDS)
    t = np.asarray(rec.t)
    f_int = np.asarray(metrics.internal_series(rec, grasps))  # (T, k, 6)
    squeeze = _squeeze(rec, grasps)
    n_panels = 4 if squeeze else 3
    fig, axes = plt.subplots(n_panels, 1, figsize=(7, 2.7 * n_panels), sharex=True)
    if exp.kind == "free":
        if exp.name == "fig4-rot":
            ang = 2 * np.arctan2(rec.obj_quat[:, 3], rec.obj_quat[:, 0])
            ang_cmd = 2 * np.arctan2(rec.obj_quat_cmd[:, 3], rec.obj_quat_cmd[:, 0])
            axes[0].plot(t, ang, label="yaw")
            axes[0].plot(t, ang_cmd, "--", label="command")
            axes[0].set_ylabel("yaw (rad)")
        else:
            axes[0].plot(t, rec.obj_pos[:, 2], label="z")
            axes[0].plot(t, rec.obj_pos_cmd[:, 2], "--", label="command")
            axes[0].set_ylabel("bar centre z (m)")
        axes[0].legend(loc="best")
        err = (rec.obj_pos - rec.obj_pos_cmd) * 1e3
        for i, ax_name in enumerate("xyz"):
            axes[1].plot(t, err[:, i], label=ax_name)
        b_mm = 1e3 * b.pos_err
        verdict = _verdict(1e3 * float(np.max(m["pos_err_max_m"])), m["pass_pos_err"], "mm")
        mark_bound(axes[1], b_mm, "<", axis="y", verdict=verdict, label=f"bound ±{b_mm:g} mm")
        axes[1].axhline(-b_mm, color="tab:red", ls="--", lw=1.0)
        axes[1].set_ylabel("position error (mm)")
        axes[1].legend(loc="best")
    else:
        axes[0].plot(t, rec.env_wrench_w[:, 2], label="contact force (scale)")
        axes[0].plot(t, rec.f_ext_hat_w[:, 2], lw=0.8, label="estimate")
        axes[0].axhline(b.force_cmd, color="k", ls="--", lw=0.8, label="command")
        t_on = float(np.asarray(m["t_first_contact_s"])) + b.settle_after_contact
        if np.isfinite(t_on):
            lo, hi = b.force_cmd - b.force_tol, b.force_cmd + b.force_tol
            axes[0].fill_between([t_on, t[-1]], lo, hi, color="tab:red", alpha=0.12, lw=0,
                                 label=f"bound {b.force_cmd:g} ± {b.force_tol:g} N")  # fmt: skip
        verdict = _verdict(float(np.asarray(m["contact_force_err_max_N"])), m["pass_contact_force"], "N error")
        axes[0].text(0.98, 0.04, verdict, transform=axes[0].transAxes, ha="right", va="bottom", fontsize=8,
                     color="tab:red")  # fmt: skip
        axes[0].set_ylabel("external force Z (N)")
        axes[0].legend(loc="best")
        axes[1].plot(t, rec.obj_pos[:, 2], label="z")
        axes[1].plot(t, rec.obj_pos_cmd[:, 2], "--", label="command")
        axes[1].set_ylabel("bar centre z (m)")
        axes[1].legend(loc="best")
    line = np.asarray(metrics.grasp_line_series(rec, f_int))  # (T, k)
    axes[2].plot(t, line[:, 0], label="internal force along the grasps' line (arm 1)")
    for i, ax_name in enumerate("xyz"):
        axes[2].plot(t, f_int[:, 0, i], lw=0.7, label=f"internal force {ax_name}")
    peak = float(np.max(m["int_force_max_N"]))
    mark_bound(axes[2], b.int_force, "<", axis="y", verdict=_verdict(peak, m["pass_int_force"], "N"),
               label=f"bound ±{b.int_force:g} N")  # fmt: skip
    axes[2].axhline(-b.int_force, color="tab:red", ls="--", lw=1.0)
    if exp.kind != "free" and "int_force_settled_max_N" in m:
        # The bound holds over the whole run; the settled window's peak is a second figure.
        t_on = float(np.asarray(m["t_first_contact_s"])) + b.settle_after_contact
        if np.isfinite(t_on):
            settled = float(np.max(m["int_force_settled_max_N"]))
            axes[2].axvline(t_on, color="0.4", ls=":", lw=1.0, label=f"settled from here: peak {settled:.3g} N")
    axes[2].set_ylabel("internal force error (N)" if squeeze else "internal force (N)")
    axes[2].legend(loc="upper left", fontsize=7)
    for i, measured, commanded in squeeze:
        axes[3].plot(t, measured, color=f"C{i}", label=f"hand {i + 1}: internal force along its command")
        axes[3].plot(t, commanded, "--", color=f"C{i}", lw=0.8, label=f"hand {i + 1}: command")
    if squeeze:
        axes[3].set_ylabel("squeeze (N)")
        axes[3].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    verdict = "PASS" if bool(m["pass"]) else "FAIL"
    fig.suptitle(f"{exp.name}: {exp.description} [{verdict}]", fontsize=9)
    fig.tight_layout()
    return fig
