"""The impact on the scale (``objimp bench --impact``): fig5's whole-run internal-force peak
on the nominal world, on the MuJoCo C engine, against each factor varied alone.

The base is fig5 on its previous scale, the flat stiff pad of
``scenes/dual_bar_scale_hard_pad.xml`` (the world the impact's 2.1 N was measured on).
Each row changes one thing of it (the plant's model, the scene, the task, the gains or the
module periods) and runs the experiment; it reports the peak internal force per
axis over the whole run and over the settled window, the contact force's error from 1 s
after contact, the time of first contact and the bar's speed then. ``origin`` says whose
the factor is: the paper's hardware, the paper's law, or a modelling choice of ours.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import platform
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax.numpy as jnp
import mujoco
import numpy as np

from objimp_jax import backends, c_loop, controller, metrics
from objimp_jax.backends import cpu_model
from objimp_jax.bench.common import log, now
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene

HARDWARE, LAW, MODEL = "paper's hardware", "paper's law", "our modelling choice"


@dataclasses.dataclass(frozen=True)
class Factor:
    """One row: ``name``, its ``origin``, and what it changes (each optional): ``scene``
    replaces the base's, ``model`` edits the plant's ``mujoco.MjModel`` in place, ``move``
    and ``gains`` are merged into the experiment's, ``timing`` replaces the paper's periods."""

    name: str
    origin: str
    scene: str | None = None
    model: Callable[[mujoco.MjModel], None] | None = None
    move: dict[str, Any] | None = None
    gains: dict[str, Any] | None = None
    timing: controller.Timing | None = None


def _geom(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _pad_solref(tc: float) -> Callable[[mujoco.MjModel], None]:
    def f(m):
        for g in ("scale_pad_geom", "bar_geom"):
            m.geom_solref[_geom(m, g)] = (tc, 1.0)

    return f


def _scale(stiffness: float | None = None, damping: float | None = None) -> Callable[[mujoco.MjModel], None]:
    def f(m):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "scale_slide")
        if stiffness is not None:
            mg = float(m.body_mass[m.jnt_bodyid[j]] + 1e-6) * 9.81
            m.jnt_stiffness[j] = stiffness
            m.qpos_spring[m.jnt_qposadr[j]] = mg / stiffness  # rest at slide position 0 under gravity
        if damping is not None:
            m.dof_damping[m.jnt_dofadr[j]] = damping

    return f


def _welds(tc: float) -> Callable[[mujoco.MjModel], None]:
    def f(m):
        m.eq_solref[:] = (tc, 1.0)

    return f


def _solver(kind: int) -> Callable[[mujoco.MjModel], None]:
    def f(m):
        m.opt.solver = kind

    return f


def factors() -> list[Factor]:
    """The rows of the table, the nominal world first."""
    S = mujoco.mjtSolver
    return [
        Factor("base: fig5 on the hard pad (as it shipped before)", "-"),
        Factor("approach 0.15 m in 6 s (slower at contact)", MODEL, move=dict(T=6.0)),
        Factor("approach 0.15 m in 1.5 s (faster at contact)", MODEL, move=dict(T=1.5)),
        Factor("approach 0.13 m in 3 s (contact near the end)", MODEL, move=dict(dp=(0.0, 0.0, -0.13))),
        Factor("pad contact solref 0.005 s", MODEL, model=_pad_solref(0.005)),
        Factor("pad contact solref 0.01 s", MODEL, model=_pad_solref(0.01)),
        Factor("pad contact solref 0.02 s", MODEL, model=_pad_solref(0.02)),
        Factor("scale spring 1000 N/m", MODEL, model=_scale(stiffness=1000.0)),
        Factor("scale spring 4000 N/m", MODEL, model=_scale(stiffness=4000.0)),
        Factor("scale damping 20 N s/m", MODEL, model=_scale(damping=20.0)),
        Factor("scale damping 80 N s/m", MODEL, model=_scale(damping=80.0)),
        Factor("detection at 1 N", MODEL, move=dict(detect_force=1.0)),
        Factor("detection at 4 N", MODEL, move=dict(detect_force=4.0)),
        Factor("force ramp 0.25 s", MODEL, move=dict(ramp=0.25)),
        Factor("force ramp 1.0 s", MODEL, move=dict(ramp=1.0)),
        Factor("both modules every physics step (0.1 ms)", HARDWARE, timing=controller.Timing.single_rate(1)),
        Factor("both modules every 1.7 ms, in phase", HARDWARE, timing=controller.Timing.single_rate(17)),
        Factor("eq. 9 with the commanded acceleration", LAW, gains=dict(fext_mode="commanded")),
        Factor("internal-force PI off", LAW, gains=dict(int_kp=0.0, int_ki=0.0)),
        Factor("grasp welds solref 0.001 s (stiffer)", MODEL, model=_welds(0.001)),
        Factor("grasp welds solref 0.004 s (softer)", MODEL, model=_welds(0.004)),
        Factor("solver CG", MODEL, model=_solver(S.mjSOL_CG)),
        Factor("solver PGS", MODEL, model=_solver(S.mjSOL_PGS)),
        Factor("control: scale damping times 1 + 1e-6 (rounding)", "-", model=_scale(damping=40.0 * (1 + 1e-6))),
        Factor("the pad of dual_bar_scale.xml: crowned, rubber (solref 0.05 s)", MODEL, scene="dual_bar_scale"),
    ]


BASE_SCENE = "dual_bar_scale_hard_pad"


def base_experiment(duration: float | None = None) -> paper.Experiment:
    """fig5 on :data:`BASE_SCENE`, its duration or ``duration`` s."""
    exp = dataclasses.replace(paper.get("fig5"), scene=BASE_SCENE)
    return exp if duration is None else dataclasses.replace(exp, duration=duration)


def run_factor(f: Factor, base: paper.Experiment | None = None, dtype: Any = jnp.float64) -> dict[str, Any]:
    """One fig5 (``base``: :func:`base_experiment`) on the C engine with ``f`` applied."""
    exp = base or base_experiment()
    exp = dataclasses.replace(
        exp, scene=f.scene or exp.scene, move={**exp.move, **(f.move or {})}, gains={**exp.gains, **(f.gains or {})}
    )
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    if f.model is not None:
        f.model(scene.model)
    timing = f.timing or paper.timing_for(exp)
    n_windows = round(exp.duration / (timing.arm_every * scene.dt))
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
    t0 = now()
    out = c_loop.run_c(scene, ctrl, paper.build_task(exp, scene, dtype), timing, n_windows)
    m = {k: np.asarray(v) for k, v in metrics.rollout_metrics(exp.kind, out, scene.nominal.grasps, exp.bounds).items()}
    rec = out.records
    t, vz = np.asarray(rec.t), np.gradient(np.asarray(rec.obj_pos[:, 2]), np.asarray(rec.t))
    i = int(np.argmax(np.asarray(rec.scale) > exp.bounds.contact_threshold))
    f_int = np.abs(np.asarray(metrics.internal_series(rec, scene.nominal.grasps)))[..., :3].max(axis=1)  # (T, 3)
    return {
        "factor": f.name,
        "scene": exp.scene,
        "duration_s": exp.duration,
        "origin": f.origin,
        "int_force_max_N": m["int_force_max_N"].tolist(),
        "int_force_settled_max_N": m["int_force_settled_max_N"].tolist(),
        "t_peak_y_s": float(t[int(np.argmax(f_int[:, 1]))]),
        "contact_force_err_max_N": float(m["contact_force_err_max_N"]),
        "t_first_contact_s": float(m["t_first_contact_s"]),
        "speed_at_contact_m_s": float(-vz[i]),
        "pass": bool(m["pass"]),
        "run_s": now() - t0,
    }


def impact_table(
    names: Sequence[str] | None = None, base: paper.Experiment | None = None, out: str | pathlib.Path | None = None
) -> dict[str, Any]:
    """Every row of :func:`factors` (or those named), with the machine and versions; with
    ``out``, the document is written again after every row (a stopped table keeps its rows)."""
    rows, by_name = [], {f.name: f for f in factors()}
    for f in [by_name[n] for n in names] if names else factors():
        rows.append(run_factor(f, base))
        r = rows[-1]
        y, top, settled = r["int_force_max_N"][1], max(r["int_force_max_N"]), max(r["int_force_settled_max_N"])
        log(f"impact: {f.name}: peak Y {y:.3f} N (max {top:.3f}), settled {settled:.3f} N, "
            f"force err {r['contact_force_err_max_N']:.3f} N")  # fmt: skip
        if out is not None:
            write(_doc(rows), out)
    return _doc(rows)


def _doc(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "what": "fig5 nominal world, C engine, float64: the impact's internal-force peak against each factor",
        "machine": {"cpu": cpu_model(), "platform": platform.platform()},
        "versions": backends.versions(),
        "date": time.strftime("%Y-%m-%d"),
        "rows": rows,
    }


def markdown(doc: dict[str, Any]) -> str:
    """The table as BENCHMARKS.md shows it ("-": a row whose run ends before its settled
    window starts)."""
    lines = ["| factor (one at a time) | whose | contact at (s) | speed then (mm/s) | peak X / Y / Z, whole run (N) "
             "| settled max (N) | force error (N) |", "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in doc["rows"]:
        x, y, z = r["int_force_max_N"]
        window = r["t_first_contact_s"] + 1.0 < r.get("duration_s", 6.0)
        settled = f"{max(r['int_force_settled_max_N']):.3f}" if window else "-"
        err = f"{r['contact_force_err_max_N']:.3f}" if window else "-"
        lines.append(
            f"| {r['factor']} | {r['origin']} | {r['t_first_contact_s']:.3f} | {1e3 * r['speed_at_contact_m_s']:.0f} "
            f"| {x:.3f} / **{y:.3f}** / {z:.3f} | {settled} | {err} |"
        )
    return "\n".join(lines)


def write(doc: dict[str, Any], out: str | pathlib.Path) -> None:
    pathlib.Path(out).write_text(json.dumps(doc, indent=2) + "\n")
