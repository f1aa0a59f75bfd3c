"""What ``objimp tune`` shows: ``report.md`` and its plots, from the run's report document.

* :func:`markdown`: the start, tuned and paper's gains side by side (and each baseline's
  best), their held-out pass rates with Wilson 95 % intervals overall, per bound and over
  the feasible worlds, the worlds no controller can pass and their oracle, every method's
  rollouts and best objective, the common-random-numbers check and the timings.
* :func:`history_png`: the training objective and the held-out pass rate against iteration.
* :func:`methods_png`: the best objective found against world rollouts, every method.
* :func:`series_png`: position error and internal force on the nominal world.
* :func:`compare_methods_png`: ``objimp tune --compare``'s best objective against compute.
* :func:`compare_png`: several runs' objective and held-out pass rate against iteration
  on one figure (``python -m objimp_jax.tuning.report OUT.png REPORT.json ...``).
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
from typing import Any

import numpy as np

SET_NAMES = {
    "start": "start",
    "tuned": "tuned (gradient)",
    "grid_best": "grid's best",
    "random_best": "random's best",
    "cmaes_best": "CMA-ES's best",
    "paper": "paper's",
}
METHOD_NAMES = {"gradient": "gradient (forward mode)", "grid": "grid", "random": "random search", "cmaes": "CMA-ES"}


def _rate(c: dict[str, Any] | None) -> str:
    if not c or not c.get("n_worlds"):
        return "–"
    lo, hi = c["pass_rate_ci"]
    return f"{c['n_pass']}/{c['n_worlds']} = {c['n_pass'] / c['n_worlds']:.3f} ({lo:.3f}–{hi:.3f})"


def _bound_rate(c: dict[str, Any], n: int) -> str:
    lo, hi = c["pass_rate_ci"]
    return f"{c['n_pass']}/{n} ({lo:.2f}–{hi:.2f})"


def _num(v: Any) -> str:
    return "–" if v is None else f"{v:.4g}"


def markdown(doc: dict[str, Any]) -> str:
    """``report.md``: the run in a page (module docstring)."""
    res, sets = doc["results"], list(doc["results"])
    v, host = doc["versions"], doc.get("host", {})
    held_n = res["tuned"]["heldout"]["n_worlds"]
    train_n = res["tuned"]["train"]["n_worlds"]
    L = [
        f"# objimp tune: {doc['experiment']}",
        "",
        f"{doc['duration_s']:g} s of {doc['experiment']} ({doc['scene']}), {doc['precision']}, solver "
        f"{doc['solver']['setting']}; {train_n} training worlds, {held_n} held-out worlds the tuner never saw; "
        f"objective: {doc['objective_spec']['form']} form, {doc['objective_spec']['robust']} over worlds. "
        f"Device: {v['device']}, host of {host.get('cpus')} CPUs ({v.get('host_cpu', host.get('machine'))}), "
        f"{host.get('date')}; jax {v['jax']}, mujoco {v['mujoco']}.",
        "",
        "## Gains",
        "",
        "| parameter | " + " | ".join(SET_NAMES.get(s, s) for s in sets) + " |",
        "| --- | " + " | ".join("---:" for _ in sets) + " |",
    ]
    for label in doc["tuned_parameters"]:
        L.append(f"| `{label}` | " + " | ".join(_num(res[s]["tuned_values"][label]) for s in sets) + " |")
    L += ["", f"## Held-out pass rate ({held_n} worlds; Wilson 95 % intervals)", ""]
    bounds = list(res["tuned"]["heldout"]["per_bound"])
    L.append("| gains | all bounds | " + " | ".join(bounds) + " | feasible worlds | infeasible worlds |")
    L.append("| --- | --- | " + " | ".join("---" for _ in bounds) + " | --- | --- |")
    for s in sets:
        h = res[s]["heldout"]
        row = [SET_NAMES.get(s, s), _rate(h)] + [_bound_rate(h["per_bound"][b], h["n_worlds"]) for b in bounds]
        row += [_rate(h["feasible"]), _rate(h["infeasible"])]
        L.append("| " + " | ".join(row) + " |")
    L += [
        "",
        "Training worlds, all bounds: "
        + "; ".join(f"{SET_NAMES.get(s, s)} {_rate(res[s]['train'])}" for s in sets)
        + ".",
        "",
    ]
    f = doc["feasibility"]
    L += ["## Worlds no controller can pass", ""]
    if f["rule"] is None:
        L.append("None by construction for this experiment (see `objimp_jax/experiments/feasibility.py`).")
    else:
        L.append(
            f"Rule: {f['rule']}. Training: {len(f['infeasible_train'])} of {train_n}; "
            f"held-out: {len(f['infeasible_heldout'])} of {held_n}."
        )
        o = f["oracle"]
        if o is not None:
            n = len(o["worlds"])
            cf = {k: o[k]["per_bound_n_pass"].get("contact_force") for k in ("tuned", "paper")}
            L.append(
                f"Oracle (the same held-out worlds with the sensor biases and the object-mass error removed): "
                f"tuned gains pass {o['tuned']['n_pass']}/{n} (the contact-force bound {cf['tuned']}/{n}), "
                f"the paper's {o['paper']['n_pass']}/{n} (contact force {cf['paper']}/{n})."
            )
    L += ["", "## Methods on the same objective and training worlds", ""]
    L.append("| method | world rollouts | best training objective | best within the gradient's rollouts | wall s |")
    L.append("| --- | ---: | ---: | ---: | ---: |")
    g, c = doc["gradient"], doc["comparison"]
    L.append(
        f"| {METHOD_NAMES['gradient']} ({g['tangents_per_rollout']} tangents per rollout) | {g['rollouts']} | "
        f"{doc['best_objective']:.4g} | {doc['best_objective']:.4g} | {g['wall_s']:.0f} |"
    )
    for name, m in doc["methods"].items():
        cm = c["methods"][name]
        L.append(
            f"| {METHOD_NAMES.get(name, name)} | {m['rollouts']} | {m['best_objective']:.4g} | "
            f"{_num(cm['best_at_gradient_budget'])} | {m['wall_s']:.0f} |"
        )
    L.append("")
    for name, cm in c["methods"].items():
        if cm["gradient_within"]:
            L.append(
                f"* The gradient came within {100 * c['within']:g} % of the {METHOD_NAMES.get(name, name)}'s best "
                f"after {cm['gradient_rollouts_to_within']} rollouts ({cm['rollout_ratio']:.3g} times fewer than "
                f"its {cm['rollouts']})."
            )
        else:
            gap = (c["gradient_best"] - cm["best_objective"]) / abs(cm["best_objective"])
            L.append(
                f"* The gradient did not come within {100 * c['within']:g} % of the {METHOD_NAMES.get(name, name)}"
                f"'s best: {c['gradient_best']:.4g} against {cm['best_objective']:.4g} ({100 * gap:+.1f} %)."
            )
    crn = doc["crn_check"]
    L += [
        "",
        f"Common random numbers: the start's training objective is {crn['gradient_program']:.10g} in the "
        f"gradient program and {crn['evaluation_program']:.10g} in the evaluation program (the same worlds and "
        f"noise keys; difference {crn['abs_diff']:.2g}).",
        "",
    ]
    t = doc["timings"]
    L += [
        f"Time: {t['total_s']:.0f} s in all, {t['compile_s']:.0f} s of it compiling; {doc['rollouts_total']} world "
        "rollouts.",
        "",
        "![objective and held-out pass rate against iteration](objective.png)",
        "",
        "![best objective against rollouts](methods.png)",
        "",
        "![nominal world](trajectories.png)",
        "",
    ]
    return "\n".join(L)


def _figure_bytes(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _history_axes(ax: Any, ax2: Any, doc: dict[str, Any], label: str, color: str) -> None:
    h = doc["gradient"]["history"]
    ax.plot(
        [e["iteration"] for e in h], [e["objective"] for e in h], "o-", ms=3, color=color, label=f"{label}: objective"
    )
    checked = [e for e in h if e.get("heldout_pass_rate") is not None]
    if checked:
        ax2.plot(
            [e["iteration"] for e in checked],
            [e["heldout_pass_rate"] for e in checked],
            "s--",
            ms=4,
            color=color,
            label=f"{label}: held-out pass rate",
        )


def history_png(doc: dict[str, Any]) -> bytes:
    """The training objective and (where measured) the held-out pass rate against iteration."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax2 = ax.twinx()
    _history_axes(ax, ax2, doc, "gradient", "C0")
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"objective ({doc['objective_spec']['form']}, training worlds)")
    ax2.set_ylabel("held-out pass rate")
    ax2.set_ylim(-0.02, 1.02)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="center right")
    return _figure_bytes(fig)


def methods_png(doc: dict[str, Any]) -> bytes:
    """The best objective found against world rollouts, for the gradient and each baseline."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    g = doc["gradient"]["trace"]
    ax.plot(g["rollouts"], g["best_objective"], "o-", ms=3, label=METHOD_NAMES["gradient"])
    for name, m in doc["methods"].items():
        ax.step(m["trace"]["rollouts"], m["trace"]["best_objective"], where="post", label=METHOD_NAMES.get(name, name))
    ax.axhline(doc["results"]["paper"]["train"]["objective"], color="k", ls=":", lw=1, label="paper's gains")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("world rollouts")
    ax.set_ylabel("best objective so far (training worlds)")
    ax.set_title(
        f"{doc['experiment']}, {doc['duration_s']:g} s, {doc['results']['tuned']['train']['n_worlds']} training worlds",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    return _figure_bytes(fig)


def series_png(t: np.ndarray, series: dict[str, dict[str, np.ndarray]], kind: str, bounds: Any = None) -> bytes:
    """Position error and internal force of every gain set on the nominal world."""
    plt = _pyplot()
    from objimp_jax import metrics

    fig, axs = plt.subplots(1, 2, figsize=(9.6, 3.4))
    for name, s in series.items():
        axs[0].plot(t, 1e3 * np.asarray(s["pos_err_m"]), label=SET_NAMES.get(name, name))
        axs[1].plot(t, np.asarray(s["int_force_N"]), label=SET_NAMES.get(name, name))
    b = metrics.PAPER_BOUNDS if bounds is None else bounds
    axs[0].axhline(1e3 * b.pos_err, color="r", ls="--", lw=1)
    axs[1].axhline(b.int_force, color="r", ls="--", lw=1)
    axs[0].set_ylabel("max |position error| over axes, mm")
    axs[1].set_ylabel("max |internal force| over arms, axes, N")
    for ax in axs:
        ax.set_xlabel("t, s")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    fig.suptitle("nominal world" + (" (contact task)" if kind != "free" else ""), fontsize=9)
    return _figure_bytes(fig)


def compare_png(docs: list[dict[str, Any]], labels: list[str]) -> bytes:
    """Several runs (e.g. two objectives on the same worlds): objective (left axis, log)
    and held-out pass rate (right axis) against iteration."""
    plt = _pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(10.4, 3.8))
    for i, (doc, label) in enumerate(zip(docs, labels, strict=True)):
        h = doc["gradient"]["history"]
        it = [e["iteration"] for e in h]
        axs[0].plot(
            it, np.asarray([e["objective"] for e in h]) / h[0]["objective"], "o-", ms=3, color=f"C{i}", label=label
        )
        checked = [e for e in h if e.get("heldout_pass_rate") is not None]
        axs[1].plot(
            [e["iteration"] for e in checked],
            [e["heldout_pass_rate"] for e in checked],
            "s-",
            ms=4,
            color=f"C{i}",
            label=label,
        )
    axs[0].set_yscale("log")
    axs[0].set_ylabel("training objective / its start")
    axs[1].set_ylabel(f"held-out pass rate ({docs[0]['results']['tuned']['heldout']['n_worlds']} worlds)")
    axs[1].set_ylim(-0.02, 1.02)
    for ax in axs:
        ax.set_xlabel("iteration")
        ax.legend(fontsize=7)
    d = docs[0]
    fig.suptitle(
        f"{d['experiment']}, {d['duration_s']:g} s, {d['results']['tuned']['train']['n_worlds']} training "
        f"worlds, {d['versions']['device']}",
        fontsize=9,
    )
    return _figure_bytes(fig)


def compare_methods_png(doc: dict[str, Any]) -> bytes:
    """``objimp tune --compare``: per problem, every method's best objective against compute
    (world-rollout equivalents, log), the median over seeds as a line and their range as a band."""
    plt = _pyplot()
    probs = doc["problems"]
    fig, axs = plt.subplots(1, len(probs), figsize=(6.0 * len(probs), 3.8), squeeze=False)
    for ax, (name, p) in zip(axs[0], probs.items(), strict=True):
        seeds = list(p["seeds"])
        top = max(max(p["seeds"][s][m]["compute"]) for s in seeds for m in p["methods"])
        low = min(min(p["seeds"][s][m]["compute"]) for s in seeds for m in p["methods"])
        grid = np.geomspace(low, top, 200)
        for i, m in enumerate(p["methods"]):
            curves = []
            for s in seeds:
                c, b = np.asarray(p["seeds"][s][m]["compute"]), np.asarray(p["seeds"][s][m]["best"])
                idx = np.searchsorted(c, grid, side="right") - 1
                curves.append(np.where(idx >= 0, b[np.maximum(idx, 0)], np.nan))
            curves = np.asarray(curves)
            ok = ~np.all(np.isnan(curves), axis=0)
            med = np.nanmedian(curves[:, ok], axis=0)
            ax.plot(grid[ok], med, color=f"C{i}", label=m, lw=1.5 if m in ("adam", "lm") else 1.0)
            ax.fill_between(grid[ok], np.nanmin(curves[:, ok], axis=0), np.nanmax(curves[:, ok], axis=0),
                            color=f"C{i}", alpha=0.12, lw=0)  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("compute, world-rollout equivalents")
        ax.set_ylabel("best objective so far (training worlds)")
        ax.set_title(f"{name}: {p['experiment']}, {p['duration_s']:g} s, {p['n_train']} worlds, "
                     f"{len(seeds)} seeds", fontsize=9)  # fmt: skip
        ax.legend(fontsize=7)
    return _figure_bytes(fig)


def main(argv: list[str] | None = None) -> int:
    """``python -m objimp_jax.tuning.report OUT.png REPORT.json[=LABEL] ...``: :func:`compare_png`
    of the runs; with one report and ``--render``, ``report.md``, ``objective.png`` and
    ``methods.png`` written again from it into the folder ``OUT``."""
    ap = argparse.ArgumentParser(prog="python -m objimp_jax.tuning.report", description=main.__doc__)
    ap.add_argument("out", help="the PNG to write (with --render: the folder)")
    ap.add_argument("reports", nargs="+", help="report.json of objimp tune, each optionally =LABEL")
    ap.add_argument("--render", action="store_true", help="write one run's report.md and plots again")
    args = ap.parse_args(argv)
    docs, labels = [], []
    for r in args.reports:
        path, _, label = r.partition("=")
        docs.append(json.loads(pathlib.Path(path).read_text()))
        labels.append(label or path)
    out = pathlib.Path(args.out)
    if args.render:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.md").write_text(markdown(docs[0]))
        (out / "objective.png").write_bytes(history_png(docs[0]))
        (out / "methods.png").write_bytes(methods_png(docs[0]))
        return 0
    out.write_bytes(compare_png(docs, labels))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
