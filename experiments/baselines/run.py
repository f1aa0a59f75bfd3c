"""``objimp baselines --out DIR``: the paper's law against the baselines it
argues against, on the same worlds, for fig4, fig4-rot and fig5 at 1x, 2x and 4x the paper's
speed.

Controllers (:data:`CONTROLLERS`): this law (``Q = I``, the paper's experiments); this law
without its internal-force PI; this law with a non-uniform ``Q``; and the baselines of
:mod:`objimp_jax.law` (``Gains.variant``): ``no_distribution`` (Schneider and Cannon
style), ``symmetric`` (Uchiyama and Dauchez style) and ``master_slave``. Every one runs
through the same arm module (eq. 16), plant, sensing and metrics.

Speeds. At ``s``x the move lasts ``T / s`` (same path, ``s`` times the velocity, ``s²`` the
acceleration). The horizon is the experiment's own at every speed, so one compiled rollout
serves all three speeds of a controller (the faster moves hold still longer at the end;
the bounds are peaks over the whole run, so the extra hold can only add to them).

Worlds. For each controller, experiment and speed: world 0 is nominal (the plant is the
controller's model, no sensor noise) and gives the peak errors in the table; worlds
1..N draw the Monte Carlo uncertainties of :data:`UNCERTAIN` with
:func:`objimp_jax.experiments.montecarlo.sample_world` (the same draws for every controller) and give
the pass rate with its Wilson 95 % interval (a diverged world fails).

Devices. ``--device gpu`` runs the worlds batched on MJX in float32 through
:class:`objimp_jax.experiments.batched.Runner` (one compile per scene and horizon: every
controller's worlds in one batch, the variant picked per world). ``--device cpu`` runs each world on the MuJoCo C engine
(:func:`objimp_jax.c_loop.run_c`, the same controller code, float64), which compiles only
the controller. ``--quick`` (CPU) shortens everything so it runs on a small CPU: fig4 and
fig4-rot move a quarter of the distance in a quarter of the time (the same peak speed)
and hold 0.15 s; fig5 runs at 4x only, for 2.2 s, so the 2 s hold bound is not applied
(its pass rate drops that one bound); Monte Carlo at 1x only (fig5: 4x).

Outputs in DIR: ``cells/*.json`` (one per controller, experiment and speed; a rerun with
the same settings reuses them), ``results.json``, ``baselines.png`` and ``RESULTS.md``;
``--publish`` copies the last two into ``experiments/baselines/``. ``--merge DIR...`` adds
the cells of earlier runs with other settings (a CPU run beside a GPU run, say) that this
run lacks; the table names each cell's run, and the cells this run has too are shown in a
second table (the same cells measured another way, e.g. with more Monte Carlo worlds).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import datetime
import json
import os
import pathlib
import platform
import shutil
import time
from typing import Any

import numpy as np

from objimp_jax import progress
from objimp_jax.experiments.baselines.spec import (
    CONTROLLERS,
    DEFAULT_WORLDS,
    EXPERIMENTS,
    QUICK_CONTACT_DURATION,
    QUICK_CONTACT_SPEEDS,
    QUICK_FRACTION,
    QUICK_HOLD,
    QUICK_T0,
    SEED,
    SPEEDS,
    UNCERTAIN,
)
from objimp_jax.experiments.config import DEFAULT_PRECISION

HERE = pathlib.Path(__file__).resolve().parent


@dataclasses.dataclass(frozen=True)
class _MonteCarlo:
    """What :func:`objimp_jax.experiments.montecarlo.sample_world` and ``world_inputs`` read of a config."""

    seed: int
    uncertain: dict[str, Any]


def _mc(uncertain: bool) -> _MonteCarlo:
    from objimp_jax.experiments.config import Dist

    return _MonteCarlo(SEED, {k: Dist(**v) for k, v in UNCERTAIN.items()} if uncertain else {})


def scaled_experiment(name: str, speed: int, quick: bool, solver: str | None = None):
    """The paper's experiment ``name`` at ``speed`` times its speed (see the module docstring)."""
    from objimp_jax.experiments import paper

    exp = paper.get(name)
    mv = dict(exp.move)
    duration = exp.duration
    if quick and exp.kind == "free":
        mv["dp"] = tuple(QUICK_FRACTION * x for x in mv["dp"])
        mv["angle"] = QUICK_FRACTION * mv["angle"]
        mv["T"] = QUICK_FRACTION * mv["T"]
        mv["t0"] = QUICK_T0
        duration = QUICK_T0 + mv["T"] / speed + QUICK_HOLD
    elif quick:
        duration = QUICK_CONTACT_DURATION
    mv["T"] = mv["T"] / speed
    changes = {"solver": solver} if solver is not None else {}
    return dataclasses.replace(exp, name=f"{name}@{speed}x", move=mv, duration=duration, **changes)


def cells_to_run(args) -> list[tuple[str, int, bool]]:
    """(experiment, speed, with Monte Carlo) for this run."""
    out = []
    for e in args.experiments:
        speeds = [s for s in args.speeds if not (args.quick and e == "fig5") or s in QUICK_CONTACT_SPEEDS]
        for s in speeds:
            mc = not args.quick or s == (QUICK_CONTACT_SPEEDS[0] if e == "fig5" else 1)
            out.append((e, s, mc))
    return out


# ------------------------------------------------------------------------------ running


def _summary(kind: str, per_world: dict[str, np.ndarray], n_mc: int, quick: bool) -> dict[str, Any]:
    """Nominal peaks (world 0) and the Monte Carlo pass rate (worlds 1..)."""
    from objimp_jax.experiments.montecarlo import wilson

    def nominal(k):
        return np.asarray(per_world[k][0], float)

    flags = [k for k in per_world if k.startswith("pass_") and not (quick and kind == "contact" and k == "pass_hold")]
    ok = np.all(np.stack([np.asarray(per_world[k], bool) for k in flags]), axis=0) & ~np.asarray(
        per_world["diverged"], bool
    )
    out: dict[str, Any] = {
        "int_force_max_N": float(np.max(nominal("int_force_max_N"))),
        "nominal_pass": bool(ok[0]),
        "nominal_diverged": bool(per_world["diverged"][0]),
        "bounds_applied": [f[5:] for f in flags],
    }
    if kind == "free":
        out["pos_err_max_mm"] = 1e3 * float(np.max(nominal("pos_err_max_m")))
        out["rot_err_max_mrad"] = 1e3 * float(nominal("rot_err_max_rad"))
        out["int_moment_max_Nm"] = float(np.max(nominal("int_moment_max_Nm")))
    else:
        out["contact_force_err_max_N"] = float(nominal("contact_force_err_max_N"))
        out["contact_force_mean_N"] = float(nominal("contact_force_mean_N"))
        out["t_first_contact_s"] = float(nominal("t_first_contact_s"))
    if n_mc:
        k = int(ok[1:].sum())
        out["mc"] = {
            "n_worlds": n_mc,
            "n_pass": k,
            "pass_rate": k / n_mc,
            "pass_rate_ci": list(wilson(k, n_mc)),
            "n_diverged": int(np.sum(per_world["diverged"][1:])),
            "n_pass_per_bound": {f[5:]: int(np.sum(np.asarray(per_world[f][1:], bool))) for f in flags},
        }
    return out


def _inputs(runner, overrides: dict[str, Any], n_mc: int):
    """Batched inputs (world 0 nominal, 1..n_mc sampled) for one controller."""
    from objimp_jax.experiments import montecarlo

    k, n = runner.scene.k, runner.scene.n_joints
    draws = [montecarlo.sample_world(_mc(False), k, 0, n)] + [
        montecarlo.sample_world(_mc(True), k, w, n) for w in range(1, n_mc + 1)
    ]
    ctrl0 = runner.controller(**overrides)
    return montecarlo.world_inputs(_mc(True), runner, ctrl0, draws, np.arange(n_mc + 1))


class _Program:
    """One compiled batched program and how to split its worlds back into cells."""

    def __init__(self, fn, args, order, per_cell):
        self.fn, self.args, self.order, self.per_cell = fn, args, order, per_cell
        self.exe, self.compile_s = None, 0.0

    def compile(self) -> None:
        t0 = time.perf_counter()
        from objimp_jax import programs

        self.exe = programs.compile_program("baselines", self.fn, self.args, {"cells": [list(c) for c in self.order]})
        self.compile_s = time.perf_counter() - t0

    def execute(self) -> dict[tuple, dict[str, np.ndarray]]:
        import jax

        res = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(self.exe(*self.args)))
        b = self.per_cell
        return {c: {k: v[i * b : (i + 1) * b] for k, v in res.items()} for i, c in enumerate(self.order)}


def _gpu_program(pairs: list[tuple[str, int, Any, str]], n_mc: int, dtype) -> _Program:
    """Every world of the cells ``pairs`` (experiment, speed, scaled experiment, controller;
    one scene and horizon, controllers of one variant) as one batched MJX program."""
    import jax
    import jax.numpy as jnp

    from objimp_jax import engine
    from objimp_jax.experiments import batched

    parts, tasks, order, runners = [], [], [], {}
    for e, s, exp, n in pairs:
        if (e, s) not in runners:
            runners[(e, s)] = batched.Runner(exp, dtype)
        runner = runners[(e, s)]
        parts.append(_inputs(runner, CONTROLLERS[n][1], n_mc))
        tasks.append(jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_mc + 1, *jnp.shape(x))), runner.task))
        order.append((e, s, n))
    if len(_groups([n for *_, n in pairs])) > 1:
        # one compiled rollout for every variant: each world's module picked by its index
        from objimp_jax.params import per_world_variant

        parts = [(p[0].replace(gains=per_world_variant(p[0].gains)), *p[1:]) for p in parts]
    exp0 = pairs[0][2]
    _, fn, _ = batched.batched_program(
        bool(jax.config.jax_enable_x64),
        exp0.scene,
        exp0.coulomb_scale,
        runner.timing,
        runner.n_windows_for(exp0),
        exp0.kind,
        task_per_world=True,
        bounds=exp0.bounds,
    )
    cat = lambda trees: jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *trees)  # noqa: E731
    plants = runner.nominal_plants(np.concatenate([np.asarray(p[1]) for p in parts]))
    worlds = engine.worlds(cat([p[0] for p in parts]), plants, cat([p[2] for p in parts]), cat([p[3] for p in parts]),
                           runner.n_windows_for(exp0), dtype)  # fmt: skip
    return _Program(fn, (runner.mx, runner.d0, cat(tasks), worlds), order, n_mc + 1)


def _scaled_scene(scene, factor: float):
    """The scene with its C-engine object mass and inertia times ``factor`` (the plant only)."""
    import copy

    if factor == 1.0:
        return scene
    m = copy.deepcopy(scene.model)
    m.body_mass[scene.obj_body] *= factor
    m.body_inertia[scene.obj_body] *= factor
    return dataclasses.replace(scene, model=m)


def _run_cpu(exp, names: list[str], n_mc: int, dtype) -> dict[str, dict[str, np.ndarray]]:
    """Each world of each controller on the C engine."""
    import jax

    from objimp_jax import c_loop, metrics
    from objimp_jax.experiments import batched

    runner = batched.Runner(exp, dtype)
    n_windows = runner.n_windows_for(exp)
    out = {}
    for n in names:
        ctrls, scale, noise, keys = _inputs(runner, CONTROLLERS[n][1], n_mc)
        worlds = []
        for i in range(n_mc + 1):
            one = jax.tree_util.tree_map(lambda x, i=i: x[i], (ctrls, noise, keys))
            r = c_loop.run_c(_scaled_scene(runner.scene, float(scale[i])), one[0], runner.task, runner.timing,
                              n_windows, one[1], one[2])  # fmt: skip
            worlds.append(
                jax.tree_util.tree_map(
                    np.asarray, metrics.rollout_metrics(exp.kind, r, runner.scene.nominal.grasps, exp.bounds)
                )
            )
        out[n] = {k: np.stack([w[k] for w in worlds]) for k in worlds[0]}
    return out


def _groups(names: list[str]) -> list[list[str]]:
    """Controllers grouped by variant (one compiled rollout per group)."""
    by: dict[str, list[str]] = {}
    for n in names:
        by.setdefault(CONTROLLERS[n][1].get("variant", "object_impedance"), []).append(n)
    return list(by.values())


def _run_all_gpu(pending, n_mc: int, dtype, save, bar) -> None:
    """One program per scene (and horizon), holding every experiment, speed and controller
    on it (the variants through :func:`objimp_jax.params.per_world_variant`, so one compile
    serves them all: on a GPU the run time of these batches is set by the number of steps
    more than by the number of worlds); the programs are traced and compiled side by side
    (threads), then run one after the other."""
    programs: dict[tuple, list] = {}
    for e, s, exp, _, todo in pending:
        for n in todo:
            programs.setdefault((exp.scene, exp.duration), []).append((e, s, exp, n))
    progs = {key: _gpu_program(pairs, n_mc, dtype) for key, pairs in programs.items()}
    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, len(progs))) as pool:
        list(pool.map(lambda p: p.compile(), progs.values()))
    progress.write(f"baselines: compiled {len(progs)} programs in {time.perf_counter() - t0:.1f} s")
    for key, prog in progs.items():
        t1 = time.perf_counter()
        res = prog.execute()
        wall = time.perf_counter() - t1
        exps = {(e, s): exp for e, s, exp, _ in programs[key]}
        for (e, s, n), r in res.items():
            save(e, s, exps[(e, s)], n, r, n_mc, wall)
        bar.update(len(res), f"{key[0]} {key[1]} s: {len(res)} cells x {n_mc + 1} worlds in {wall:.1f} s")


def run(args) -> dict[str, Any]:
    from objimp_jax import outputs, runtime
    from objimp_jax.experiments import tables

    out = pathlib.Path(args.out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    settings = {"device": args.device, "quick": args.quick, "worlds": args.worlds, "seed": SEED}
    if args.device == "gpu":  # the C engine (CPU path) runs MuJoCo's own solver
        settings["solver"] = getattr(args, "solver", None) or "each experiment's"
    precision = args.precision or DEFAULT_PRECISION
    settings["precision"] = precision
    cells: dict[str, Any] = {}
    t_all = time.perf_counter()
    with runtime.precision(precision) as dtype:
        versions = tables.versions()
        # each cell says where it ran, so the cells of a run stopped early still do
        where = {"machine": _machine(args.device, versions), "versions": versions, "command": _command(args)}
        pending = []  # (experiment, speed, scaled experiment, Monte Carlo worlds, controllers to run)
        for e, s, mc in cells_to_run(args):
            todo = []
            for n in args.controllers:
                path = out / "cells" / f"{e}_{s}x_{n}.json"
                doc = json.loads(path.read_text()) if path.exists() else {}
                if doc.get("settings") == settings:
                    cells[path.stem] = doc
                else:
                    todo.append(n)
            if todo:
                pending.append(
                    (
                        e,
                        s,
                        scaled_experiment(e, s, args.quick, getattr(args, "solver", None)),
                        args.worlds if mc else 0,
                        todo,
                    )
                )

        def save(e, s, exp, n, res, n_mc, wall):
            doc = {"experiment": e, "speed": s, "controller": n, "kind": exp.kind, "move": exp.move,
                   "duration_s": exp.duration, "settings": settings, "wall_s_group": wall,
                   "date_utc": _now(), **where, **_summary(exp.kind, res, n_mc, args.quick)}  # fmt: skip
            path = out / "cells" / f"{e}_{s}x_{n}.json"
            outputs.write_text(path, json.dumps(tables.jsonable(doc), indent=1) + "\n")
            cells[path.stem] = doc

        with progress.Bar(sum(len(p[-1]) for p in pending), "baselines", "cell") as bar:
            if args.device == "gpu":
                _run_all_gpu(pending, args.worlds, dtype, save, bar)
            else:
                for e, s, exp, n_mc, todo in pending:
                    for group in _groups(todo):
                        t0 = time.perf_counter()
                        res = _run_cpu(exp, group, n_mc, dtype)
                        wall = time.perf_counter() - t0
                        for n in group:
                            save(e, s, exp, n, res[n], n_mc, wall)
                        bar.update(len(group), f"{e} {s}x {', '.join(group)}: {wall:.1f} s")
    # Every cell of these settings in DIR, so runs split by --experiments add up to one table.
    for path in sorted((out / "cells").glob("*.json")):
        d = json.loads(path.read_text())
        if d.get("settings") == settings and d.get("controller") in CONTROLLERS:
            cells.setdefault(path.stem, d)
    head = {
        "settings": settings,
        "date_utc": _now(),
        **where,
        "wall_s": time.perf_counter() - t_all,
        "cells_wall_s": _cells_wall(cells.values()),
    }
    runs, also = [head], {}
    for other in args.merge:
        runs += _merge(pathlib.Path(other), cells, also)
    doc = {**head, "runs": runs, "cells": cells, "also": also}
    outputs.write_text(out / "results.json", json.dumps(tables.jsonable(doc), indent=1) + "\n")
    from objimp_jax.experiments.baselines import report

    report.plot(doc, out / "baselines.png")
    outputs.write_text(out / "RESULTS.md", report.markdown(doc))
    if args.publish:
        for f in ("RESULTS.md", "baselines.png"):
            shutil.copyfile(out / f, HERE / f)
    return doc


def _command(args) -> str:
    """The command line that makes this run (for the record of each cell)."""
    words = ["--out", str(args.out), "--device", args.device, "--worlds", str(args.worlds)]
    words += ["--experiments", *args.experiments, "--speeds", *map(str, args.speeds)]
    words += ["--controllers", *args.controllers]
    words += ["--quick"] * bool(args.quick) + (["--precision", args.precision] if args.precision else [])
    words += ["--solver", args.solver] if getattr(args, "solver", None) else []
    words += ["--merge", *map(str, args.merge)] if args.merge else []
    return "objimp baselines " + " ".join(words)


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")


def _machine(device: str, versions: dict[str, str]) -> str:
    out = f"{platform.machine()}, {os.cpu_count()} CPU cores; jax device {versions['device']}"
    return out + (f" ({_gpu_name()})" if device == "gpu" else "")


def _cells_wall(cells) -> float:
    """Compute time of the cells, s (cells computed together share their group's time)."""
    return float(sum({float(c.get("wall_s_group", 0.0)) for c in cells}))


def _stopped_run(folder: pathlib.Path) -> dict[str, Any]:
    """The document of a run that stopped before writing results.json, from its cells."""
    cells = {p.stem: json.loads(p.read_text()) for p in sorted((folder / "cells").glob("*.json"))}
    if not cells:
        raise FileNotFoundError(folder / "results.json")
    runs = []
    for c in cells.values():
        if any(r["settings"] == c.get("settings") for r in runs):
            continue
        same = [d for d in cells.values() if d.get("settings") == c.get("settings")]
        runs.append({
            "settings": c.get("settings"),
            "command": c.get("command", "not recorded") + " (stopped before writing results.json)",
            "date_utc": max(str(d.get("date_utc", "not recorded")) for d in same),
            "machine": c.get("machine", "not recorded"),
            "versions": c.get("versions", {"jax": "not recorded", "mujoco": "not recorded"}),
            "wall_s": _cells_wall(same),
            "cells_wall_s": _cells_wall(same),
        })  # fmt: skip
    return {"runs": runs, "cells": cells}


def _merge(folder: pathlib.Path, cells: dict[str, Any], also: dict[str, Any]) -> list[dict[str, Any]]:
    """Add the cells of an earlier run's ``results.json`` in ``folder`` that this run lacks
    to ``cells`` (each keeps its own settings, shown in the table), and those it has to
    ``also`` (keyed ``run-key``, shown in a table of their own); returns that run's heads."""
    from objimp_jax.errors import ObjimpError

    path = folder / "results.json"
    try:
        other = json.loads(path.read_text()) if path.exists() else _stopped_run(folder)
        runs, theirs = other.get("runs") or [{k: v for k, v in other.items() if k != "cells"}], other["cells"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ObjimpError(f"--merge {folder}: no readable results.json ({type(e).__name__}: {e})") from None
    known = {k: c for k, c in theirs.items() if c.get("controller") in CONTROLLERS}
    added = {k: c for k, c in known.items() if k not in cells}
    kept = {f"{folder.name}-{k}": c for k, c in known.items() if k in cells}
    cells.update(added)
    also.update(kept)
    mine = (*added.values(), *kept.values())
    used = {json.dumps(c.get("settings"), sort_keys=True) for c in mine}
    heads = [r for r in runs if json.dumps(r.get("settings"), sort_keys=True) in used]
    # a run made by several commands (split by --controllers, say) names them all
    for i, r in enumerate(heads):
        cmds = sorted({c["command"] for c in mine if c.get("settings") == r.get("settings") and "command" in c})
        if len(cmds) > 1:
            heads[i] = {**r, "command": "`, `".join(cmds)}
    return heads


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``objimp baselines`` (validated by :func:`check_args`)."""
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    p.add_argument("--worlds", type=int, default=None, help="Monte Carlo worlds per controller, experiment, speed")
    p.add_argument("--quick", action="store_true", help="short horizons, few worlds (CPU)")
    p.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), metavar="EXP")
    p.add_argument("--speeds", nargs="+", type=int, default=list(SPEEDS), metavar="S")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), metavar="NAME")
    p.add_argument("--precision", choices=("float32", "float64"), default=None,
                   help="default float64 (float32 reads its wrist forces with ~0.14 N of rounding noise)")  # fmt: skip
    p.add_argument("--merge", nargs="+", default=[], metavar="DIR",
                   help="add the cells of earlier runs' output folders that this run lacks (their settings are kept "
                   "and shown), e.g. a CPU run of fig5 beside a GPU run of fig4")  # fmt: skip
    p.add_argument("--publish", action="store_true", help="copy RESULTS.md and the plot to experiments/baselines/")
    from objimp_jax.solvers import SOLVERS

    p.add_argument("--solver", choices=tuple(SOLVERS), default=None,
                   help="MJX's constraint-solver setting on the GPU path (default: each experiment's own)")  # fmt: skip


def check_args(a: argparse.Namespace) -> argparse.Namespace:
    """Refuse unknown names and bad numbers in one line; fill in the default world count."""
    from objimp_jax.errors import ObjimpError

    for name, given, known in (("experiment", a.experiments, EXPERIMENTS), ("controller", a.controllers, CONTROLLERS)):
        for g in given:
            if g not in known:
                raise ObjimpError(f"unknown {name} {g!r}; known: {', '.join(known)}")
    for s in a.speeds:
        if s <= 0:
            raise ObjimpError(f"--speeds: must be positive, got {s}")
    if a.quick and a.device == "gpu":
        raise ObjimpError("--quick is the CPU path; leave it out with --device gpu")
    if a.worlds is None:
        a.worlds = DEFAULT_WORLDS["quick" if a.quick else a.device]
    if a.worlds < 0:
        raise ObjimpError(f"--worlds: must not be negative, got {a.worlds}")
    from objimp_jax import outputs

    outputs.check_output_dir(a.out, "baselines")
    for other in a.merge:
        if not pathlib.Path(other).is_dir():
            raise ObjimpError(f"--merge {other}: no such folder")
    return a


def parse_args(argv: list[str]) -> argparse.Namespace:
    """``objimp baselines`` options from ``argv`` (the words after ``baselines``), checked."""
    p = argparse.ArgumentParser(prog="objimp baselines", description=__doc__.split("\n")[0])
    add_arguments(p)
    a = p.parse_args(argv)
    return check_args(a)


def _gpu_name() -> str:
    import jax

    return getattr(jax.devices()[0], "device_kind", "unknown card")
