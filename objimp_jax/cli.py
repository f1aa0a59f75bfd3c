"""The ``objimp`` command line, the top layer of the package.

Every user mistake ends with one line on stderr, ``objimp: error: ...``, and exit code 2;
nothing is left half-written, and every output path is checked before anything is
simulated (:mod:`objimp_jax.outputs`). ``-v`` names the backends in use and, off a
terminal, writes a progress line per chunk (:mod:`objimp_jax.progress`).

Imports run one way: the core (``objimp_jax.se3`` ... ``objimp_jax.metrics``) under the
jobs (``objimp_jax.experiments``, ``objimp_jax.tuning``, ``objimp_jax.bench``) under this
module; nothing below imports it.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys
import time
from typing import Any

from objimp_jax.errors import ObjimpError
from objimp_jax.runtime import configure_jax, set_precision


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import pathlib

    from objimp_jax import outputs
    from objimp_jax.experiments import paper, reproduce

    dtype = set_precision(args.precision)  # main restores the caller's mode
    names = [args.name] if args.name else list(paper.PAPER)
    for n in names:
        paper.get(n)  # refuse an unknown name before anything runs
    if args.scene is not None and not args.name:
        raise ObjimpError("--scene: name one experiment (objimp reproduce fig5 --scene dual_bar_scale_hard_pad)")
    exps = {n: paper.get(n) if args.scene is None else paper.on_scene(paper.get(n), args.scene) for n in names}
    if args.engine not in reproduce.ENGINES:
        raise ObjimpError(f"unknown engine {args.engine!r}; known: {', '.join(reproduce.ENGINES)}")
    gains: dict[str, Any] = dict.fromkeys(names)
    if args.gains:
        from objimp_jax.experiments.config import load_gains_file
        from objimp_jax.plant import load_scene

        for n in names:  # refuse gains that do not build before anything runs
            path = paper.tuned_gains_file(n) if args.gains == paper.TUNED else args.gains
            gains[n] = load_gains_file(path)
            exp = exps[n]
            try:
                paper.make_gains(exp, load_scene(exp.scene), **gains[n])
            except ObjimpError as e:
                raise ObjimpError(f"{path}: {e}") from None
    out = pathlib.Path(args.out)
    targets = {n: out if args.name else out / n for n in names}
    if not args.name:
        outputs.check_output_dir(out, "reproduce")
    for target in targets.values():
        outputs.check_output_dir(target, "reproduce")
    if args.video and not args.name:
        raise ObjimpError("--video: name one experiment (objimp reproduce fig4 --video fig4.mp4)")
    _check_video(args)
    all_pass = True
    for n in names:
        t0 = time.perf_counter()
        result = reproduce.run_experiment(
            exps[n], engine=args.engine, dtype=dtype, coulomb_scale=args.coulomb, gains=gains[n], solver=args.solver
        )
        target = targets[n]
        reproduce.write_outputs(result, target)
        m = result["metrics"]
        all_pass &= bool(m["pass"])
        summary = ", ".join(
            f"{k}={_fmt(v)}" for k, v in m.items() if not k.startswith("pass") and k not in ("near_singular",)
        )
        print(
            f"{n}: {'PASS' if bool(m['pass']) else 'FAIL'} ({time.perf_counter() - t0:.1f} s, "
            f"compile {result['compile_s']:.1f} s) {summary} -> {target}"
        )
        _write_video(args, target / "trajectory.npz")
    return 0 if all_pass else 1


def _cmd_sweep(args: argparse.Namespace) -> int:
    from objimp_jax.experiments import config, sweep

    cfg = config.load_sweep(args.config)  # every config error is raised before DIR is touched
    doc = sweep.run_sweep(cfg, args.out, force=args.force)
    t = doc["timings"]
    print(
        f"sweep: {doc['n_pass']}/{doc['n_configurations']} configurations pass ({t['total_s']:.1f} s, "
        f"compile {t['compile_s']:.1f} s, {t['chunks_reused']} chunks resumed) -> {args.out}"
    )
    return 0


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from objimp_jax.experiments import config, montecarlo

    cfg = config.load_montecarlo(args.config)
    doc = montecarlo.run_montecarlo(cfg, args.out, force=args.force)
    t, lo, hi = doc["timings"], *doc["pass_rate_ci"]
    print(
        f"montecarlo: pass rate {doc['pass_rate']:.3f} (95 % CI {lo:.3f}-{hi:.3f}) over {doc['n_worlds']} worlds, "
        f"{doc['n_diverged']} diverged ({t['total_s']:.1f} s, compile {t['compile_s']:.1f} s) -> {args.out}"
    )
    inf = doc.get("infeasible", {})
    if inf.get("n_worlds"):
        f, o = doc["feasible"], doc["feasibility"]["oracle"]
        flo, fhi = f["pass_rate_ci"]
        n, cf = len(o["worlds"]), o["per_bound_n_pass"].get("contact_force")
        print(
            f"montecarlo: {inf['n_worlds']} worlds no controller can pass (their pass rate {inf['pass_rate']:.3f}; "
            f"with the sensor biases removed {o['n_pass']}/{n} pass, the contact-force bound {cf}/{n}); the other "
            f"{f['n_worlds']}: pass rate {f['pass_rate']:.3f} (95 % CI {flo:.3f}-{fhi:.3f})"
        )
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    import pathlib

    from objimp_jax.experiments import montecarlo

    _check_video(args)
    result = montecarlo.replay(args.file, args.out, solver=args.solver)
    m = result["metrics"]
    print(
        f"replay: {'PASS' if bool(m['pass']) else 'FAIL'} (run {result['run_s']:.1f} s, compile "
        f"{result['compile_s']:.1f} s) -> {args.out}"
    )
    _write_video(args, pathlib.Path(args.out) / "trajectory.npz")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from objimp_jax import render

    render.check_video_path(args.out, "--out", args.width, args.height)
    traj = render.load_trajectory(args.trajectory)
    if args.verbose:
        print(f"objimp: rendering through MUJOCO_GL={render.check_renderer()}", file=sys.stderr)
    r = render.render(traj, args.out, args.fps, args.width, args.height, args.speed, args.time, args.force_scale,
                      traj.experiment)  # fmt: skip
    print(f"render: {r['frames']} frames ({r['s_per_frame']:.3f} s each, {r['bytes'] / 1e3:.0f} kB) -> {args.out}")
    return 0


def _check_video(args: argparse.Namespace) -> None:
    """``--video``: its path and options, and an OpenGL to draw with, before anything runs."""
    if args.video:
        from objimp_jax import render

        render.check_video_path(args.video, "--video", args.width, args.height)
        backend = render.check_renderer()
        if args.verbose:
            print(f"objimp: rendering through MUJOCO_GL={backend}", file=sys.stderr)


def _write_video(args: argparse.Namespace, trajectory) -> None:
    if args.video:
        from objimp_jax import render

        traj = render.load_trajectory(trajectory)
        r = render.render(traj, args.video, args.fps, args.width, args.height, args.speed, None, args.force_scale,
                          traj.experiment)  # fmt: skip
        print(f"video: {r['frames']} frames ({r['s_per_frame']:.3f} s each) -> {args.video}")


def _cmd_tune(args: argparse.Namespace) -> int:
    from objimp_jax.tuning import config, tune

    if args.compare and args.gradient_check:
        raise ObjimpError("tune: --compare and --gradient-check are two different runs; give one")
    if args.compare:
        from objimp_jax.tuning import compare

        return compare.main_from_args(args)
    if len(args.config) != 1 or (args.seeds, args.trials, args.batch) != (None, None, None):
        raise ObjimpError("tune takes one config; several configs, --seeds, --trials and --batch go with --compare")
    cfg = config.load_tune(args.config[0])  # every config error is raised before DIR is touched
    if args.gradient_check:
        from objimp_jax.tuning import gradcheck

        doc = gradcheck.main(cfg, args.out, f"objimp tune {args.config[0]} --gradient-check --out {args.out}")
        fine = sum(bool(p["agrees_at"]) for p in doc["params"].values())
        print(
            f"gradient check: {fine} of {len(doc['params'])} derivatives agree with central differences at some step; "
            f"the objective {'falls' if doc['descends'] else 'does not fall'} along -g/|g| "
            f"(steps {', '.join(f'{s:g}' for s in doc['descends']) or 'none'}) -> {args.out} (gradient_check.md)"
        )
        return 0
    ck = pathlib.Path(args.out) / tune.CHECKPOINT
    doc = tune.run_tune(cfg, args.out, checkpoint=ck)
    shutil.rmtree(ck, ignore_errors=True)  # complete: the report holds everything the checkpoint did
    lo, hi = doc["heldout_pass_rate_ci"]
    base = "".join(
        f"; {name} best {m['best_objective']:.4g} in {m['rollouts']} rollouts" for name, m in doc["methods"].items()
    )
    paper = doc["results"]["paper"]["heldout"]
    print(
        f"tune: objective {doc['initial_objective']:.4g} -> {doc['best_objective']:.4g} in "
        f"{doc['gradient']['rollouts']} rollouts{base}; "
        f"paper's gains {doc['results']['paper']['train']['objective']:.4g}; "
        f"held-out pass rate {doc['heldout_pass_rate']:.3f} (95 % CI {lo:.3f}-{hi:.3f}), the paper's gains "
        f"{paper['pass_rate']:.3f} ({doc['timings']['total_s']:.1f} s, compile {doc['timings']['compile_s']:.1f} s) "
        f"-> {args.out} (report.md)"
    )
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.evidence:
        from objimp_jax.bench.evidence import check_args, main_from_args

        check_args(args.out, args.budget, args.keep, args.resume)
        return main_from_args(args)
    if args.keep or args.resume or args.rehearsal:
        raise ObjimpError("--keep, --resume and --rehearsal go with --evidence")
    if args.out:
        from objimp_jax import outputs

        outputs.check_output_file(args.out)
    from objimp_jax.bench.run import main_from_args

    return main_from_args(args)


def _cmd_baselines(args: argparse.Namespace) -> int:
    from objimp_jax.experiments.baselines import run

    run.check_args(args)
    run.run(args)
    return 0


def _fmt(v) -> str:
    import numpy as np

    a = np.asarray(v)
    if a.dtype == bool:
        return str(bool(a))
    if a.ndim == 0:
        return f"{float(a):.4g}"
    return "[" + ", ".join(f"{x:.3g}" for x in a.ravel()) + "]"


def _solver_argument(p: argparse.ArgumentParser) -> None:
    from objimp_jax.solvers import SOLVERS

    p.add_argument(
        "--solver",
        default=None,
        choices=tuple(SOLVERS),
        help="MJX's constraint-solver setting (default: the experiment's own, chosen by the solver check)",
    )


def _video_arguments(p: argparse.ArgumentParser, flag: str | None) -> None:
    """Options of a video; ``flag`` (``--video``) adds the optional output file itself."""
    if flag:
        p.add_argument(flag, default=None, metavar="FILE",
                       help="also render the run into FILE (.mp4, .gif, or .png for its last instant)")  # fmt: skip
    p.add_argument("--fps", type=float, default=30.0, help="video frames per second (default 30)")
    p.add_argument("--width", type=int, default=640, help="frame width, pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="frame height, pixels (default 480)")
    p.add_argument("--speed", type=float, default=1.0, help="seconds of the run per second of video (default 1)")
    p.add_argument("--force-scale", type=float, default=None, metavar="M_PER_N",
                   help="scale of the force arrows, m per N (default: the run's largest wrist force 0.5 m; "
                   "MuJoCo draws an arrow at half the length given)")  # fmt: skip


def _verbose_argument(p: argparse.ArgumentParser, default: object) -> None:
    p.add_argument("-v", "--verbose", action="store_true", default=default,
                   help="name the backends in use; off a terminal, a progress line per chunk")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="objimp", description="Object-impedance coordination of several arms (JAX/MJX).")
    _verbose_argument(p, False)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="reproduce the paper's experiments (fig4, fig4-rot, fig5)")
    r.add_argument("name", nargs="?", help="one experiment; the paper's three (fig4, fig4-rot, fig5) when omitted")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--engine", default="mjx", help="mjx (default) or c (the MuJoCo C engine)")
    r.add_argument("--device", default="cpu", choices=("cpu", "gpu"), help="where JAX runs (default cpu)")
    r.add_argument("--precision", default="float64", choices=("float32", "float64"))
    r.add_argument(
        "--coulomb",
        type=float,
        default=None,
        help="factor on the arms' Coulomb friction (default: the experiment's, 0; 1 = the toolbox's values)",
    )
    r.add_argument(
        "--gains",
        default=None,
        help="TOML file with a [gains] table (e.g. tuned_gains.toml of objimp tune), or 'tuned': the gains "
        "shipped tuned for the experiment",
    )
    r.add_argument(
        "--scene",
        default=None,
        help="with one experiment: another scene it may run on (fig5, fig5-slide: dual_bar_scale_hard_pad, "
        "the flat stiff pad fig5 ran on before)",
    )
    _solver_argument(r)
    _video_arguments(r, "--video")
    r.set_defaults(func=_cmd_reproduce)
    b = sub.add_parser("bench", help="closed-loop throughput on MJX (batched) and on the MuJoCo C engine")
    b.add_argument("--device", default=None, choices=("cpu", "gpu"), help="where JAX runs (default: what it finds)")
    b.add_argument("--quick", action="store_true", help="tiny batches and horizons (a CPU smoke run)")
    b.add_argument("--out", default=None, help="JSON file to write (with --evidence: a folder, resumable)")
    b.add_argument(
        "--evidence",
        action="store_true",
        help="the GPU figures in one call, within --budget (default 540 s): the bench in float32 and float64 with "
        "the C engine, the 4096-world Monte Carlo, the GPU sweep and the fig4 tune, each part's JSON in --out",
    )
    b.add_argument("--keep", default=None, metavar="DIR",
                   help="with --evidence: where to write the files to carry back (default OUT/keep)")  # fmt: skip
    b.add_argument("--resume", default=None, metavar="FILE",
                   help="with --evidence: an earlier run's evidence.tar.gz, unpacked into --out first")  # fmt: skip
    b.add_argument("--rehearsal", action="store_true",
                   help="with --evidence: every part at tiny sizes (a CPU rehearsal of the GPU run)")  # fmt: skip
    b.add_argument("--batches", default=None, help="comma-separated batch sizes, e.g. 1,64,16384")
    b.add_argument("--steps", type=int, default=None, help="physics steps per world and run (rounded up to arm ticks)")
    b.add_argument("--repeats", type=int, default=None, help="timed runs per measurement, median (default 3)")
    b.add_argument("--sections", default=None, help="comma-separated subset of the sections (see BENCHMARKS.md)")
    b.add_argument("--budget", type=float, default=None,
                   help="seconds; skip optional sections that would overrun (--evidence: default 540)")  # fmt: skip
    b.add_argument("--compile-workers", type=int, default=None, help="threads compiling batch sizes (GPU default 4)")
    b.add_argument("--precision", default=None, choices=("float32", "float64"), help="default float32")
    b.add_argument("--matmul-precision", default="highest", help="jax_default_matmul_precision (default highest)")
    b.add_argument(
        "--solver-check",
        action="store_true",
        help="every experiment's metrics, MJX's default solver against each candidate setting, then exit",
    )
    b.add_argument("--experiments", default=None, help="with --solver-check: comma-separated subset (default all)")
    b.add_argument(
        "--all-candidates",
        action="store_true",
        help="with --solver-check: every candidate in both precisions, also past an experiment's first agreeing one",
    )
    b.add_argument(
        "--from-cells",
        action="store_true",
        help="with --solver-check: write the check's document from the cells already done, running nothing",
    )
    b.add_argument(
        "--impact",
        action="store_true",
        help="fig5's impact on the scale: the whole-run internal-force peak on the C engine against each factor "
        "varied alone (BENCHMARKS.md), then exit",
    )
    b.add_argument(
        "--impact-duration",
        type=float,
        default=None,
        metavar="S",
        help="with --impact: simulated seconds per row (default fig5's 6 s)",
    )
    b.add_argument(
        "--precision-check",
        default=None,
        metavar="CONFIG",
        help="float32 against float64: the held bar's wrist-reading noise and a Monte Carlo config's flip rate "
        "under a 1e-6 change of the gains, then exit",
    )
    b.set_defaults(func=_cmd_bench)
    for name, helptext, func in (
        ("sweep", "batched sweep of gains and plant parameters from a TOML config", _cmd_sweep),
        ("montecarlo", "Monte Carlo robustness over sampled worlds from a TOML config", _cmd_montecarlo),
    ):
        c = sub.add_parser(name, help=helptext)
        c.add_argument("config", help="TOML config (see experiments/configs/)")
        c.add_argument("--out", required=True, help="output folder (resumable)")
        c.add_argument("--device", default=None, choices=("cpu", "gpu"), help="where JAX runs (default: what it finds)")
        c.add_argument("--force", action="store_true", help="discard results of a different config in --out")
        c.add_argument(
            "--coordinator",
            default=None,
            metavar="HOST:PORT",
            help="several hosts: JAX's multi-process runtime (jax.distributed) with this coordinator; each "
            "process runs its share of the chunks into the same --out on a shared filesystem",
        )
        c.add_argument("--num-processes", type=int, default=None, help="with --coordinator: number of processes")
        c.add_argument("--process-id", type=int, default=None, help="with --coordinator: this process's index")
        c.set_defaults(func=func)
    t = sub.add_parser("tune", help="tune gains against the paper's bounds (forward-mode gradient and grid search)")
    t.add_argument("config", nargs="+", help="TOML config (see experiments/configs/tune_demo.toml); with "
                   "--compare, one or more")  # fmt: skip
    t.add_argument("--out", required=True, help="output folder")
    t.add_argument("--compare", action="store_true", help="the gradient methods against random, grid and CMA-ES "
                   "search and Optuna's TPE and CMA-ES on the same objective, worlds and compute, over seeds: "
                   "compare.md, compare.json, compare.png (needs the 'compare' extra)")  # fmt: skip
    t.add_argument("--seeds", type=int, default=None, help="with --compare: seeds, each its own training worlds "
                   "(default 5)")  # fmt: skip
    t.add_argument("--trials", type=int, default=None, help="with --compare: candidates of each search method "
                   "(default 200)")  # fmt: skip
    t.add_argument("--batch", type=int, default=None, help="with --compare: Optuna trials asked and evaluated "
                   "at once (default 8)")  # fmt: skip
    t.add_argument("--gradient-check", action="store_true", help="no tune: the forward-mode gradient at the start "
                   "gains against central differences, and the objective along its descent direction "
                   "(gradient_check.md, gradient_check.json)")  # fmt: skip
    t.add_argument("--device", default=None, choices=("cpu", "gpu"), help="where JAX runs (default: what it finds)")
    t.set_defaults(func=_cmd_tune)
    bl = sub.add_parser("baselines", help="the paper's law against the baselines it argues against (table, plot)")
    from objimp_jax.experiments.baselines.run import add_arguments

    add_arguments(bl)
    bl.set_defaults(func=_cmd_baselines)
    rp = sub.add_parser("replay", help="re-run one world of a Monte Carlo worst_*.json, with reproduce's outputs")
    rp.add_argument("file", help="a worst_*.json written by objimp montecarlo")
    rp.add_argument("--out", required=True, help="output folder")
    rp.add_argument("--device", default=None, choices=("cpu", "gpu"), help="where JAX runs (default: what it finds)")
    _solver_argument(rp)
    _video_arguments(rp, "--video")
    rp.set_defaults(func=_cmd_replay)
    rd = sub.add_parser("render", help="a video (or a still) of a run: the arms, the object, its command, the forces")
    rd.add_argument("trajectory", help="a trajectory.npz written by objimp reproduce or objimp replay")
    rd.add_argument("--out", required=True, help="FILE.mp4, FILE.gif, or FILE.png (one still, see --time)")
    rd.add_argument("--time", type=float, default=None, help="with a .png: the instant, s (default: the end)")
    rd.add_argument("--device", default="cpu", choices=("cpu", "gpu"), help="where JAX runs (default cpu)")
    _video_arguments(rd, None)
    rd.set_defaults(func=_cmd_render)
    for c in sub.choices.values():  # -v after the command too (objimp reproduce fig4 -v)
        _verbose_argument(c, argparse.SUPPRESS)
    return p


# JAX settings a command changes (configure_jax, a run's precision); main puts them back,
# so that calling it from Python (a notebook, a test) leaves the caller's JAX as it was.
RESTORED_JAX_SETTINGS = ("jax_enable_x64", "jax_default_matmul_precision")


def main(argv: list[str] | None = None) -> int:
    from objimp_jax import progress

    args = build_parser().parse_args(argv)
    was_verbose = progress.verbose()
    progress.set_verbose(args.verbose)
    import jax

    saved = {name: getattr(jax.config, name) for name in RESTORED_JAX_SETTINGS}
    try:
        configure_jax(
            args.device,
            getattr(args, "coordinator", None),
            getattr(args, "num_processes", None),
            getattr(args, "process_id", None),
        )
        if args.verbose:
            from objimp_jax import backends

            print(f"objimp: {backends.describe()}", file=sys.stderr)
        return args.func(args)
    except ObjimpError as e:
        print(f"objimp: error: {e}", file=sys.stderr)
        return 2
    finally:
        progress.set_verbose(was_verbose)
        for name, value in saved.items():
            jax.config.update(name, value)


if __name__ == "__main__":
    sys.exit(main())
