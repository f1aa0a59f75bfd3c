"""The table, the plot and the reading of the paper's claims, from ``results.json`` of
:mod:`objimp_jax.experiments.baselines.run` (every sentence about the claims is computed from the
numbers, so a rerun on other hardware rewrites it)."""

from __future__ import annotations

import io
import pathlib
from typing import Any

import numpy as np

from objimp_jax.experiments.baselines.spec import CONTROLLERS, EXPERIMENTS, SPEEDS

# The tracking figure of each experiment: (key, unit label).
TRACKING = {
    "fig4": ("pos_err_max_mm", "peak position error, mm"),
    "fig4-rot": ("rot_err_max_mrad", "peak orientation error, mrad"),
    "fig5": ("contact_force_err_max_N", "peak contact-force error, N"),
}
SAME = 0.02  # relative difference below which two values count as the same

# baseline -> what the paper says it lacks (the claim its comparison tests)
CLAIMS = {
    "symmetric": "the object's dynamics (inertia, Coriolis) in the law",
    "no_distribution": "dynamic load distribution (weighted Q) and the contact point C",
    "master_slave": "coordination through the object instead of one leading arm",
    "law_no_int_pi": "the internal-force PI",
}


def _cell(doc: dict[str, Any], e: str, s: int, c: str) -> dict[str, Any] | None:
    return doc["cells"].get(f"{e}_{s}x_{c}")


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    x = float(x)
    if not np.isfinite(x):
        return "inf"
    return f"{x:.{digits}g}"


def _mc(c: dict[str, Any]) -> str:
    mc = c.get("mc")
    if not mc:
        return "–"
    lo, hi = mc["pass_rate_ci"]
    div = f", {mc['n_diverged']} diverged" if mc["n_diverged"] else ""
    failed = [b for b, k in mc.get("n_pass_per_bound", {}).items() if k < mc["n_worlds"]]
    why = f"; failing: {', '.join(failed)}" if failed and mc["n_pass"] < mc["n_worlds"] else ""
    return f"{100 * mc['pass_rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {mc['n_worlds']}{div}{why}"


def runs(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The runs whose cells the table holds (one unless ``--merge`` added others)."""
    return doc.get("runs") or [doc]


def describe(settings: dict[str, Any]) -> str:
    """A run's settings in words."""
    gpu = settings["device"] == "gpu"
    prec = settings.get("precision", "float32" if gpu else "float64")
    engine = f"batched MJX, {prec}" if gpu else f"MuJoCo C engine, {prec}"
    quick = ", quick (shortened horizons and moves)" if settings.get("quick") else ", full horizons"
    return f"{engine}{quick}, {settings['worlds']} Monte Carlo worlds per cell"


def _run_number(doc: dict[str, Any], cell: dict[str, Any]) -> str:
    for i, r in enumerate(runs(doc), 1):
        if r.get("settings") == cell.get("settings"):
            return str(i)
    return "?"


def table(doc: dict[str, Any], cells: dict[str, Any] | None = None) -> str:
    """The table of ``cells`` (default: the document's), in experiment, speed, controller order."""
    several = len(runs(doc)) > 1
    by_key: dict[tuple, list] = {}
    for c in (doc["cells"] if cells is None else cells).values():
        by_key.setdefault((c["experiment"], c["speed"], c["controller"]), []).append(c)
    head = (
        "| experiment | speed | controller | pos. err. (mm) | orient. err. (mrad) | internal force (N) "
        "| contact-force err. (N) | nominal pass | Monte Carlo pass rate [95 % CI] |" + (" run |" if several else "")
    )
    rows = [head, "|" + " --- |" * (10 if several else 9)]
    for e in EXPERIMENTS:
        for s in SPEEDS:
            for c in CONTROLLERS:
                for x in by_key.get((e, s, c), []):
                    nominal = "diverged" if x["nominal_diverged"] else ("yes" if x["nominal_pass"] else "no")
                    rows.append(
                        f"| {e} | {s}x | {CONTROLLERS[c][0]} | {_fmt(x.get('pos_err_max_mm'))} "
                        f"| {_fmt(x.get('rot_err_max_mrad'))} | {_fmt(x['int_force_max_N'])} "
                        f"| {_fmt(x.get('contact_force_err_max_N'))} "
                        f"| {nominal} | {_mc(x)} |" + (f" {_run_number(doc, x)} |" if several else "")
                    )
    return "\n".join(rows)


def _compare(doc: dict[str, Any], base: str, key_of) -> tuple[int, int, int, list[str]]:
    """Cells where the law beats ``base`` / ties / loses on the metric ``key_of(e)``."""
    win = tie = lose = 0
    notes = []
    for e in EXPERIMENTS:
        for s in SPEEDS:
            a, b = _cell(doc, e, s, "law"), _cell(doc, e, s, base)
            if a is None or b is None:
                continue
            k = key_of(e)
            va, vb = a.get(k), b.get(k)
            if b["nominal_diverged"] and not a["nominal_diverged"]:
                win += 1
                notes.append(f"{e} {s}x: baseline diverged")
                continue
            if va is None or vb is None:
                continue
            va, vb = float(va), float(vb)
            if abs(va - vb) <= SAME * max(abs(va), abs(vb), 1e-12):
                tie += 1
            elif va < vb:
                win += 1
            else:
                lose += 1
            notes.append(f"{e} {s}x: {_fmt(va)} vs {_fmt(vb)}")
    return win, tie, lose, notes


def _verdict(win: int, tie: int, lose: int) -> str:
    n = win + tie + lose
    if n == 0:
        return "not measured"
    if win == n:
        return "holds in every cell"
    if lose == 0 and win == 0:
        return "no difference (within 2 %)"
    if lose == 0:
        return f"holds or ties ({win} better, {tie} the same)"
    if win == 0:
        return f"does not hold ({lose} worse, {tie} the same)"
    return f"holds in part ({win} better, {tie} the same, {lose} worse)"


def claims(doc: dict[str, Any]) -> str:
    lines = []
    for base, what in CLAIMS.items():
        if not any(k.endswith(f"_{base}") for k in doc["cells"]):
            continue
        lines.append(f"**Against {CONTROLLERS[base][0]}** (tests {what}):")
        w, t, lo, notes = _compare(doc, base, lambda e: TRACKING[e][0])
        lines.append(
            f"- tracking (pos. err. fig4, orient. err. fig4-rot, contact-force err. fig5; law vs baseline): "
            f"{_verdict(w, t, lo)} — {'; '.join(notes)}."
        )
        w, t, lo, notes = _compare(doc, base, lambda e: "int_force_max_N")
        lines.append(f"- internal force (law vs baseline, N): {_verdict(w, t, lo)} — {'; '.join(notes)}.")
        pr = []
        for e in EXPERIMENTS:
            for s in SPEEDS:
                a, b = _cell(doc, e, s, "law"), _cell(doc, e, s, base)
                if a and b and a.get("mc") and b.get("mc") and a.get("settings") == b.get("settings"):
                    pr.append(f"{e} {s}x {100 * a['mc']['pass_rate']:.0f} vs {100 * b['mc']['pass_rate']:.0f} %")
        if pr:
            lines.append(f"- Monte Carlo pass rate (law vs baseline): {'; '.join(pr)}.")
        lines.append("")
    w, t, lo, notes = _compare(doc, "law_q_nonuniform", lambda e: TRACKING[e][0])
    if notes:
        lines.append(
            "**Q = diag(1, 3) against Q = I** (the weight only moves load between the arms; the net wrench is "
            f"the same): tracking {_verdict(w, t, lo)} — {'; '.join(notes)}. Internal force: "
        )
        w, t, lo, notes = _compare(doc, "law_q_nonuniform", lambda e: "int_force_max_N")
        lines[-1] += (
            f"{'; '.join(notes)}. The metric splits the hands' wrenches with the Moore–Penrose inverse (equal "
            "shares), so an unequal split asked for by Q shows up in it as internal force."
        )
    return "\n".join(lines)


def _also(doc: dict[str, Any]) -> str:
    if not doc.get("also"):
        return ""
    return f"""
## The same cells, measured by another run

Cells of the table above measured again by another run (its settings in the list of runs),
for instance with more Monte Carlo worlds; the comparisons below use the table above.

{table(doc, doc["also"])}
"""


def markdown(doc: dict[str, Any]) -> str:
    rs = runs(doc)
    quick = any(r["settings"].get("quick") for r in rs)
    lines = []
    for i, r in enumerate(rs, 1):
        v = r["versions"]
        lines.append(
            f"{i}. {describe(r['settings'])}. {r['date_utc']}; {r['machine']}; jax {v['jax']}, mujoco "
            f"{v['mujoco']}; compute time of its cells {r.get('cells_wall_s', r['wall_s']):.0f} s. "
            f"Command: `{r['command']}`"
        )
    warn = (
        "**Some cells are quick CPU numbers** (shortened horizons and moves, few worlds): they show the trends, "
        "not the full experiments.\n\n"
        if quick
        else ""
    )
    return f"""# Baselines on the same worlds

{warn}Runs{" (the table's last column names each cell's run)" if len(rs) > 1 else ""}:

{chr(10).join(lines)}

Every controller runs in the same closed loop (the same plant, sensing, feedback-linearised
arms of eq. 16, rollout and metrics); only the object module differs (`Gains.variant`,
formulations in `objimp_jax/law.py`). "This law (Q = I)" is the paper's law as reproduced,
and is also the "Q = I" row of the Q comparison. Speeds: at `s`x the move takes `T / s`.
Peak errors and the nominal pass are from the nominal world (plant = model, no noise); the
Monte Carlo pass rate is over sampled worlds (bar mass and inertia x U(0.7, 1.5), the
controller's object model x N(1, 0.1), wrist force noise and bias, encoder noise; the same
worlds for every controller), a diverged world counting as a failure. Bounds: position
error < 1 mm per axis, internal force < 1 N and moment < 1 N·m per axis (fig4, fig4-rot);
contact force 10 ± 0.5 N and internal force < 1 N from 1 s after contact, held 2 s (fig5){
        " (quick: fig5's 2 s hold bound is not applied; its horizon is 2.2 s)" if quick else ""
    }.

{table(doc)}

![baselines](baselines.png)
{_also(doc)}
## Where the paper's claims hold

Computed from the table (the law against each baseline, cell by cell; values within 2 %
count as the same). Two things to read them with: in fig4 and fig4-rot the target point C
is the centre of mass and Q = I, so "no load distribution, C at COM" is this law exactly
there (the comparison can only show a difference in fig5, where C is the bar's underside);
and the internal force is measured with the Moore–Penrose split of the true wrenches, the
same for every controller.

{claims(doc)}
"""


def plot(doc: dict[str, Any], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from objimp_jax import outputs

    rows = [("tracking", None), ("internal force, N", "int_force_max_N"), ("Monte Carlo pass rate", "mc")]
    fig, axs = plt.subplots(3, 3, figsize=(13, 9), squeeze=False)
    for j, e in enumerate(EXPERIMENTS):
        for i, (label, key) in enumerate(rows):
            ax = axs[i, j]
            for idx, c in enumerate(CONTROLLERS):
                xs, ys = [], []
                for s in SPEEDS:
                    x = _cell(doc, e, s, c)
                    if x is None:
                        continue
                    if key == "mc":
                        if not x.get("mc"):
                            continue
                        y = x["mc"]["pass_rate"]
                    else:
                        y = x.get(key or TRACKING[e][0])
                    if y is None:
                        continue
                    xs.append(s)
                    ys.append(max(float(y), 1e-6) if key != "mc" else float(y))
                if xs:
                    # Markers and dashes differ, so controllers that coincide stay visible.
                    style = ("-", "--", ":", "-.")[idx % 4]
                    ax.plot(xs, ys, marker="os^vDx"[idx % 6], markersize=9 - idx, linestyle=style,
                            fillstyle="none", label=CONTROLLERS[c][0])  # fmt: skip
            ax.set_xscale("log", base=2)
            ax.set_xlim(0.8, 5.0)
            ax.set_xticks(list(SPEEDS), [f"{s}x" for s in SPEEDS])
            ax.minorticks_off()
            if key != "mc":
                ax.set_yscale("log")
            else:
                ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"{e}: {TRACKING[e][1] if key is None else label}", fontsize=9)
            ax.tick_params(labelsize=8)
    for ax in axs[0]:  # the legend on the first panel that has lines
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
            break
    fig.suptitle("baselines: " + "; ".join(f"run {i}: {describe(r['settings'])}" for i, r in enumerate(runs(doc), 1)),
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    outputs.write_bytes(path, buf.getvalue())
