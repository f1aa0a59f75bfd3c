"""The run of ``objimp bench``: defaults of a full run and of ``--quick``, the sections to run,
the compile phase (every program traced in the order of the sections and compiled on worker
threads) and the measure phase, and :func:`main_from_args`, what the command line calls."""

from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from objimp_jax import backends, mjx_loop, programs
from objimp_jax.bench.c_engine import CEngineBench
from objimp_jax.bench.common import (
    EXPERIMENT,
    GAIN_SPREAD,
    SPEED_SOLVER,
    cpu_model,
    device_name,
    log,
    make_setup,
    now,
    windows_for,
)
from objimp_jax.bench.gradient import GradientBench
from objimp_jax.bench.memory import bench_memory
from objimp_jax.bench.mjx import COMPILER_OPTIONS, Compiler, MjxBench, ScalingBench
from objimp_jax.bench.profile import ProfileBench
from objimp_jax.bench.report import table, targets, write_json
from objimp_jax.bench.solver_check import Fig4Bench, markdown, solver_check
from objimp_jax.bench.tick import TickBench
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import config, paper
from objimp_jax.runtime import set_precision
from objimp_jax.solvers import solver_settings

# Defaults of a full run and of --quick.
FULL = dict(
    batches=(16384, 1, 256, 4096, 65536, 262144),
    steps=1020,
    env_steps_per_run=1.5e7,
    min_windows=6,
    repeats=3,
    c_nsim=4096,
    c_single_nsim=64,
    c_windows=30,
    run_c_windows=(5, 125),
    check_windows=3,
    tick_calls=300,
    tick_scan=2000,
    grad_batch=256,
    grad_windows=20,
    rev_batch=256,
    profile_batch=65536,
    scaling_per_device=65536,
)
QUICK = dict(
    batches=(8,),
    steps=34,
    env_steps_per_run=None,
    min_windows=1,
    repeats=3,
    c_nsim=4,
    c_single_nsim=4,
    c_windows=2,
    run_c_windows=None,
    check_windows=2,
    tick_calls=50,
    tick_scan=100,
    grad_batch=1,
    grad_windows=2,
    rev_batch=1,
    scaling_per_device=2,
)
SECTIONS = (
    "mjx", "c_engine", "controller_tick", "memory", "gradient", "gradient_reverse", "profile", "fig4", "scaling",
)  # fmt: skip
QUICK_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory")
CPU_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory", "gradient")
GPU_SECTIONS = ("mjx", "c_engine", "controller_tick", "memory", "gradient", "profile", "fig4", "scaling")


def _parse_batches(s: str | None) -> tuple[int, ...] | None:
    if not s:
        return None
    try:
        b = tuple(int(x) for x in s.split(",") if x.strip())
    except ValueError:
        raise ObjimpError(f"--batches: expected comma-separated positive integers, got {s!r}") from None
    if not b or any(x <= 0 for x in b):
        raise ObjimpError(f"--batches: expected comma-separated positive integers, got {s!r}")
    return b


def _parse_sections(s: str | None, default: Sequence[str]) -> tuple[str, ...]:
    if not s:
        return tuple(default)
    out = tuple(x.strip() for x in s.split(",") if x.strip())
    bad = [x for x in out if x not in SECTIONS]
    if bad:
        raise ObjimpError(f"--sections: unknown section {bad[0]!r}; known: {', '.join(SECTIONS)}")
    return out


def run(
    device: str | None = None,
    quick: bool = False,
    out: str | None = None,
    batches: str | None = None,
    steps: int | None = None,
    repeats: int | None = None,
    sections: str | None = None,
    budget_s: float | None = None,
    compile_workers: int | None = None,
    precision: str = "float32",
    matmul_precision: str | None = "highest",
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON document (also written to ``out``)."""
    t_start = now()
    if precision not in ("float32", "float64"):
        raise ObjimpError(f"--precision: expected float32 or float64, got {precision!r}")
    dtype = set_precision(precision)
    if matmul_precision:
        jax.config.update("jax_default_matmul_precision", matmul_precision)
    cfg = dict(QUICK if quick else FULL)
    if batches:
        cfg["batches"] = _parse_batches(batches)
    if steps is not None:
        if steps <= 0:
            raise ObjimpError(f"--steps: expected a positive number of physics steps, got {steps}")
        cfg["steps"] = steps
        cfg["env_steps_per_run"] = None
    if repeats is not None:
        if repeats < 1:
            raise ObjimpError(f"--repeats: expected at least 1, got {repeats}")
        cfg["repeats"] = repeats
    dev = jax.devices()[0]
    if device == "gpu" and dev.platform != "gpu":
        raise ObjimpError("--device gpu: no GPU is visible to JAX")
    on_gpu = dev.platform == "gpu"
    secs = _parse_sections(sections, QUICK_SECTIONS if quick else (GPU_SECTIONS if on_gpu else CPU_SECTIONS))
    workers = compile_workers if compile_workers is not None else (4 if on_gpu else 1)
    cpu = jax.devices("cpu")[0]
    out_path = pathlib.Path(out) if out else None

    COMPILER_OPTIONS.clear()
    if quick:
        COMPILER_OPTIONS.update(programs.FAST_COMPILER_OPTIONS)
    setup = make_setup(dtype, SPEED_SOLVER)
    doc: dict[str, Any] = {
        "device": device_name(dev),
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "law_in_loop": True,
        "experiment": EXPERIMENT,
        "scene": setup.exp.scene,
        "quick": quick,
        "precision": precision,
        "matmul_precision": matmul_precision,
        "solver": solver_settings(setup.mx),
        "solver_default": solver_settings(mjx_loop.mjx_home(setup.scene, dtype)[0]),
        "timing": {
            "physics_dt_s": setup.scene.dt,
            "object_every": setup.timing.object_every,
            "arm_every": setup.timing.arm_every,
        },
        "gain_spread": GAIN_SPREAD,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()},
        "sections": list(secs),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "mjx_compiler_options": dict(COMPILER_OPTIONS),
        "versions": backends.versions(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "host_cpu": cpu_model(),
        "cpu_threads": os.cpu_count(),
        "per_batch": [],
        "best": None,
        "compile_s": None,
        "cpu_batch_env_steps_per_s": None,
        "ratio_vs_cpu_batch": None,
        "skipped": [],
    }
    log(f"objimp bench on {doc['device']} ({dev.platform}); sections {', '.join(secs)}")

    t_section = [now()]

    def finish_section(name: str) -> None:
        doc.setdefault("section_s", {})[name] = now() - t_section[0]
        t_section[0] = now()
        doc["elapsed_s"] = now() - t_start
        doc["targets"] = targets(doc)
        write_json(out_path, doc)

    def skip(name: str, why: str) -> None:
        doc["skipped"].append(f"{name} ({why})")
        log(f"skipping {name}: {why}")

    # Compile phase: every program is traced here, in the order of the sections, and
    # compiled on worker threads while the next is traced (the first one alone); the CPU
    # sections compile their law meanwhile.
    compiler = Compiler(workers, first_alone=not quick)
    mjx_b = c_b = tick_b = grad_b = prof_b = fig_b = rev_b = None
    if "mjx" in secs:
        log("tracing and compiling")
        mjx_b = MjxBench(setup, compiler)
        mjx_b.prepare(cfg["batches"], cfg["steps"], cfg["env_steps_per_run"], cfg["min_windows"])

    def prepared(name: str, make: Callable[[], Any]) -> Any:
        """Trace (and start compiling) one section; an error is recorded, not fatal."""
        try:
            return make()
        except Exception as e:
            doc.setdefault("errors", {})[name] = f"{type(e).__name__}: {str(e)[:800]}"
            log(f"{name} failed while tracing: {type(e).__name__}: {str(e)[:300]}")
            return None

    if "gradient" in secs:
        grad_b = prepared(
            "gradient", lambda: GradientBench(setup, compiler, cfg["grad_batch"], cfg["grad_windows"], "forward")
        )
    if "profile" in secs:
        pb = cfg.get("profile_batch")
        pb = pb if pb in cfg["batches"] else max(cfg["batches"])  # beside a closed-loop measurement
        nw = windows_for(pb, cfg["steps"], setup.timing.arm_every, cfg["env_steps_per_run"], cfg["min_windows"])
        prof_b = prepared("profile", lambda: ProfileBench(setup, compiler, pb, nw * setup.timing.arm_every))
    if "fig4" in secs:
        fig_b = prepared("fig4", lambda: Fig4Bench(setup, compiler))
    scale_b = None
    if "scaling" in secs:

        def scaling_prepare() -> ScalingBench:
            b = ScalingBench(setup, compiler)
            b.prepare(cfg["scaling_per_device"], cfg["steps"], cfg["env_steps_per_run"], cfg["min_windows"])
            return b

        scale_b = prepared("scaling", scaling_prepare)
    if "gradient_reverse" in secs:
        rev_b = prepared(
            "gradient_reverse",
            lambda: GradientBench(setup, compiler, cfg["rev_batch"], cfg["grad_windows"], "reverse"),
        )

    def c_prepare() -> CEngineBench:
        log("MuJoCo C engine: compiling the batched law")
        b = CEngineBench(setup, cfg, cpu)
        b.prepare()
        return b

    def tick_prepare() -> TickBench:
        log("controller alone (CPU): compiling")
        b = TickBench(setup, cfg["tick_calls"], cfg["tick_scan"], cfg["repeats"], cpu)
        b.prepare()
        return b

    if "c_engine" in secs:
        c_b = prepared("c_engine", c_prepare)
    if "controller_tick" in secs:
        tick_b = prepared("controller_tick", tick_prepare)
    deadline = None if budget_s is None else t_start + 0.75 * budget_s
    late = compiler.wait(deadline)
    for name in late:
        skip(name, "still compiling at the time budget")
    doc["compiling_during_runs"] = late
    for name, err in compiler.errors.items():
        doc.setdefault("errors", {})[name] = err
    finish_section("compile_phase")

    def ready(b: Any) -> bool:
        progs = [b.prog] if hasattr(b, "prog") else list(b.progs.values() if isinstance(b.progs, dict) else b.progs)
        return all(p.compiled is not None for p in progs)

    def in_budget(name: str, est_s: float) -> bool:
        if budget_s is None or now() - t_start + est_s <= budget_s:
            return True
        skip(name, "time budget")
        return False

    def guarded(name: str, fn: Callable[[], None]) -> None:
        """Run one section's measurement; an error is recorded and the next section runs."""
        try:
            fn()
        except Exception as e:
            import traceback

            doc.setdefault("errors", {})[name] = f"{type(e).__name__}: {str(e)[:800]}"
            log(f"{name} failed: {type(e).__name__}: {str(e)[:300]}")
            traceback.print_exc()
        finish_section(name)

    def m_mjx() -> None:
        log("MJX closed loop, batched: runs")
        mjx_b.progs = [p for p in mjx_b.progs if p.compiled is not None]
        rows = mjx_b.measure(cfg["repeats"])
        doc["per_batch"] = rows
        if rows:
            best = max(rows, key=lambda r: r["env_steps_per_s"])
            doc["best"] = {"batch": best["batch"], "env_steps_per_s": best["env_steps_per_s"]}
            first = next((r for r in rows if r["compile_alone"]), rows[0])
            doc["compile_s"] = first["lower_s"] + first["compile_s"]
            doc["compile"] = {
                "batch": first["batch"],
                "lower_s": first["lower_s"],
                "xla_compile_s": first["compile_s"],
                "alone": first["compile_alone"],
            }

    def m_c() -> None:
        log("MuJoCo C engine: runs")
        c = c_b.measure()
        doc["c_engine"] = c
        doc["cpu_batch_env_steps_per_s"] = c["all_threads"]["env_steps_per_s"]
        doc["cpu_batch_threads"] = c["all_threads"]["nthread"]
        doc["cpu_single_thread_env_steps_per_s"] = c["one_thread"]["env_steps_per_s"]
        if doc["best"]:
            doc["ratio_vs_cpu_batch"] = doc["best"]["env_steps_per_s"] / doc["cpu_batch_env_steps_per_s"]

    def m_tick() -> None:
        log("controller alone (CPU): runs")
        doc["controller_tick"] = tick_b.measure()

    def m_grad() -> None:
        log("gradient, forward mode: runs")
        doc["gradient"] = grad_b.measure(cfg["repeats"], doc["per_batch"])

    def m_prof() -> None:
        log("profile: runs")
        rate = next((r["env_steps_per_s"] for r in doc["per_batch"] if r["batch"] == prof_b.batch), None)
        doc["profile"] = prof_b.measure(cfg["repeats"], rate)

    def m_fig() -> None:
        log("figure 4, whole run: run")
        doc["fig4"] = fig_b.measure()

    def m_scaling() -> None:
        log("scaling over devices: runs")
        doc["scaling"] = scale_b.measure(cfg["repeats"])

    def m_rev() -> None:
        log("gradient, reverse mode: runs")
        doc["gradient_reverse"] = rev = rev_b.measure(cfg["repeats"], doc["per_batch"])
        fwd = doc.get("gradient")
        if fwd and fwd["batch"] == rev["batch"]:
            a, b = np.asarray(fwd["grad"]), np.asarray(rev["grad"])
            rev["rel_diff_vs_forward"] = float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-30))

    # Measure phase, in the order of the sections.
    if mjx_b is not None:
        guarded("mjx", m_mjx)
    if c_b is not None and in_budget("c_engine", 40):
        guarded("c_engine", m_c)
    if tick_b is not None:
        guarded("controller_tick", m_tick)
    if "memory" in secs:
        guarded("memory", lambda: doc.update(memory=bench_memory(doc["per_batch"], dev)))
    if grad_b is not None and ready(grad_b) and in_budget("gradient", 20):
        guarded("gradient", m_grad)
    if prof_b is not None and ready(prof_b) and in_budget("profile", 30):
        guarded("profile", m_prof)
    if fig_b is not None and ready(fig_b) and in_budget("fig4", 30):
        guarded("fig4", m_fig)
    if scale_b is not None and ready(scale_b) and in_budget("scaling", 30):
        guarded("scaling", m_scaling)
    if rev_b is not None and ready(rev_b) and in_budget("gradient_reverse", 30):
        guarded("gradient_reverse", m_rev)

    doc["elapsed_s"] = now() - t_start
    doc["targets"] = targets(doc)
    write_json(out_path, doc)
    log(table(doc))
    return doc


def main_from_args(args: argparse.Namespace) -> int:
    """``objimp bench``: the arguments of its parser (``objimp_jax.cli``), JAX already configured by
    :func:`objimp_jax.runtime.configure_jax`; ``--solver-check`` runs :func:`solver_check` instead of
    :func:`run`."""
    if getattr(args, "precision_check", None):
        from objimp_jax.bench.precision import precision_check

        config.load_montecarlo(args.precision_check)  # a bad config is refused before anything runs
        doc = {
            "device": device_name(jax.devices()[0]),
            "platform": jax.devices()[0].platform,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "versions": backends.versions(),
            **precision_check(args.precision_check),
        }
        write_json(pathlib.Path(args.out) if args.out else None, doc)
        mc = doc["monte_carlo"]
        for prec in ("float32", "float64"):
            log(f"{prec}: {mc[prec]['n_pass']}/{mc['n_worlds']} pass, {mc[prec]['n_flips']} flip under the control")
        return 0
    if getattr(args, "impact", False):
        from objimp_jax.bench import impact

        d = args.impact_duration
        if d is not None and not d > 0:
            raise ObjimpError(f"--impact-duration: expected a positive number of seconds, got {d}")
        doc = impact.impact_table(base=impact.base_experiment(d), out=args.out)
        log(impact.markdown(doc))
        return 0
    if getattr(args, "solver_check", False):
        if args.matmul_precision:
            jax.config.update("jax_default_matmul_precision", args.matmul_precision)
        names = args.experiments.split(",") if getattr(args, "experiments", None) else None
        for n in names or ():
            paper.get(n)  # an unknown experiment is refused before anything runs
        out = pathlib.Path(args.out) if args.out else None
        doc = {
            "device": device_name(jax.devices()[0]),
            "platform": jax.devices()[0].platform,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "versions": backends.versions(),
            **solver_check(
                out,
                names,
                (args.precision,) if args.precision else ("float64", "float32"),
                all_candidates=getattr(args, "all_candidates", False),
                run=not getattr(args, "from_cells", False),
            ),
        }
        write_json(out, doc)
        log(markdown(doc))
        return 0
    doc = run(
        device=args.device,
        quick=args.quick,
        out=args.out,
        batches=args.batches,
        steps=args.steps,
        repeats=args.repeats,
        sections=args.sections,
        budget_s=args.budget,
        compile_workers=args.compile_workers,
        precision=args.precision or "float32",
        matmul_precision=args.matmul_precision,
    )
    if doc.get("compiling_during_runs"):
        # Compilations of skipped sections are still running on worker threads, which the
        # interpreter would wait for: everything is written, leave now.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0
