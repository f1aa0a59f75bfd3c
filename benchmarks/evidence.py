"""``objimp bench --evidence --out DIR``: the GPU figures in one call, within a time budget.

Parts, in order of value, each stopped where the budget would be overrun:

1. ``bench``: the closed-loop benchmark (:func:`objimp_jax.bench.run.run`) in float32 with
   the C-engine baseline on all host threads, then in float64 (the batched jobs' default),
   side by side;
2. ``montecarlo``: ``montecarlo_gpu.toml`` (4096 worlds of the full figure 4) as
   ``objimp montecarlo`` runs it, timed from its own start and from the command's, then its
   program compiled a second time from the persistent cache;
3. ``sweep``: ``sweep_gpu.toml``;
4. ``tune``: ``tune_fig4_gpu.toml``, its gradient checkpointed after every iteration, for as
   many iterations (then searches and evaluation) as the budget leaves.

Each part writes ``DIR/<part>.json`` (status ``done``, ``cut`` by the budget, ``skipped`` or
``failed``; device, versions, commit, solver, precision, compile and run seconds, env-steps
per second, where each compiled program came from) and prints one line. A part already done
in ``DIR`` is not run again; a cut one resumes (the jobs' chunks, the tune's checkpoint).
After every part, the files to carry back are written to the keep folder (at most
:data:`MAX_FILES` files of at most :data:`MAX_FILE_BYTES`): every part's JSON,
``evidence.json`` (all of them) and ``evidence.tar.gz`` (``DIR``'s small state, which
``--resume`` unpacks on a fresh machine). ``--rehearsal`` runs everything at tiny sizes.
"""

from __future__ import annotations

import argparse
import copy
import datetime
import io
import json
import math
import os
import pathlib
import subprocess
import sys
import tarfile
import traceback
from collections.abc import Callable
from typing import Any, ClassVar

import jax
import numpy as np

from objimp_jax import backends, outputs, programs
from objimp_jax.bench.common import device_name, log, now
from objimp_jax.errors import ObjimpError

PARTS = ("bench", "montecarlo", "sweep", "tune")
CONFIGS = {"montecarlo": "montecarlo_gpu.toml", "sweep": "sweep_gpu.toml", "tune": "tune_fig4_gpu.toml"}
DEFAULT_BUDGET_S = 540.0
MAX_FILES = 8
MAX_FILE_BYTES = 16 * 2**20
TARBALL = "evidence.tar.gz"
# A part is not started with less than this left of the budget (a first chunk compiles for
# about a minute on a GPU: it would be killed before it wrote anything); --rehearsal: 0.
MIN_PART_S = 45.0
# Each bench run's batches and sections, and its share of the whole budget (run.run skips
# what would overrun it); --rehearsal: the --quick run in float32, one tiny batch in float64.
# One batch each (the 2026-12-13 H100 run's best), compiled alone: a second program would
# compile after it, beyond the share.
BENCH = {
    "float32": {"batches": "65536", "sections": "mjx,c_engine,memory", "share": 0.4},
    "float64": {"batches": "65536", "sections": "mjx,memory", "share": 0.3},
}
# --rehearsal: the --quick sections, each precision's rollouts on the Monte Carlo's worlds and
# horizon below (2 worlds, 147 arm windows of 17 steps: 0.25 s), timed once, so that they are
# the jobs' programs: the Monte Carlo then runs the float64 one without compiling (and a test
# session reads both from its program cache).
REHEARSAL_STEPS = 147 * 17
REHEARSAL_BENCH = {
    "float32": {"batches": "2", "steps": REHEARSAL_STEPS, "repeats": 1, "sections": None, "share": 1.0},
    "float64": {"batches": "2", "steps": REHEARSAL_STEPS, "repeats": 1, "sections": "mjx", "share": 1.0},
}
# --rehearsal: the configs' keys replaced (tiny worlds and iterations). The Monte Carlo and the
# sweep run the test suite's batched program (fig4, 0.25 s, 2 worlds, float64; it reads the
# Monte Carlo's drawn latency as inputs), which a test session compiles once for all its
# processes (tests/README.md).
REHEARSAL = {
    "montecarlo": {"n_worlds": 4, "duration": 0.25, "chunk": 2},
    "sweep": {"duration": 0.25, "chunk": 2},
    "tune": {"duration": 0.01, "n_train_worlds": 2, "n_heldout_worlds": 2, "chunk": 4,
             "tune": {"iterations": 3, "heldout_every": 2}, "search": {"methods": ["random"], "samples": 2}},
}  # fmt: skip


class XlaCacheEvents:
    """Counts of JAX's persistent-compilation-cache events (hits, entries written) since
    :meth:`mark`, from ``jax.monitoring``."""

    NAMES: ClassVar[dict[str, str]] = {
        "/jax/compilation_cache/cache_hits": "hits",
        "/jax/compilation_cache/cache_misses": "written",
        "/jax/compilation_cache/compile_requests_use_cache": "requests",
    }

    def __init__(self) -> None:
        self.counts = dict.fromkeys(self.NAMES.values(), 0)
        self.base = dict(self.counts)
        jax.monitoring.register_event_listener(self._event)

    def _event(self, event: str, **_: Any) -> None:
        if event in self.NAMES:
            self.counts[self.NAMES[event]] += 1

    def mark(self) -> None:
        self.base = dict(self.counts)

    def since_mark(self) -> dict[str, int]:
        return {k: v - self.base[k] for k, v in self.counts.items()}


def config_path(name: str) -> pathlib.Path:
    """A shipped config (``experiments/configs/``, inside the installed package)."""
    from objimp_jax import experiments

    return pathlib.Path(experiments.__file__).resolve().parent / "configs" / name


def raw_config(part: str, rehearsal: bool) -> dict[str, Any]:
    """The parsed TOML of a part's config, with :data:`REHEARSAL`'s keys under ``rehearsal``
    (the sweep's axes cut to 2 x 2 x 1 values)."""
    from objimp_jax.experiments import config

    raw = config.load_toml(config_path(CONFIGS[part]))
    if not rehearsal:
        return raw
    raw = copy.deepcopy(raw)
    for k, v in REHEARSAL[part].items():
        raw[k] = {**raw.get(k, {}), **v} if isinstance(v, dict) else v
    if part == "sweep":
        axes = {k: (v[:2] if isinstance(v, list) else {**v, "num": 2}) for k, v in raw["axes"].items()}
        raw["axes"] = {k: (v[:1] if k == "object_mass_scale" else v) for k, v in axes.items()}
    return raw


def commit() -> str | None:
    """The project's commit: ``$OBJIMP_COMMIT``, else ``git rev-parse`` where the package is a
    checkout (``-dirty`` where it has uncommitted changes), else ``None`` (an installed wheel)."""
    if os.environ.get("OBJIMP_COMMIT"):
        return os.environ["OBJIMP_COMMIT"]
    here = str(pathlib.Path(__file__).resolve().parent)

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", here, *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    head = git("rev-parse", "HEAD")
    if not head:
        return None
    return head + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def _from_cache(records: list[dict[str, Any]]) -> dict[str, int]:
    out = {"traced": 0, "cache": 0, "memory": 0}
    for r in records:
        out[r["source"]] = out.get(r["source"], 0) + 1
    return out


# ---------------------------------------------------------------------------------- parts


def part_bench(ctx: dict[str, Any]) -> dict[str, Any]:
    """Closed-loop throughput in float32 (with the C engine on all threads) and float64."""
    from objimp_jax.bench import run as bench_run

    spec = REHEARSAL_BENCH if ctx["rehearsal"] else BENCH
    doc: dict[str, Any] = {"runs": {}}
    for prec, s in spec.items():
        left = ctx["deadline"] - now()
        if left <= 0:
            doc["cut"] = f"no time left for {prec}"
            break
        budget = None if ctx["rehearsal"] else min(left, s["share"] * ctx["budget_s"])
        d = bench_run.run(quick=ctx["rehearsal"], out=str(ctx["out"] / f"bench_{prec}.json"), batches=s["batches"],
                          steps=s.get("steps"), repeats=s.get("repeats"), sections=s["sections"], budget_s=budget,
                          precision=prec)  # fmt: skip
        ctx["late_compiles"] |= bool(d.get("compiling_during_runs"))
        doc["runs"][prec] = d
    runs = doc["runs"]
    c = runs.get("float32", {}).get("c_engine") or {}
    c_rate = (c.get("all_threads") or {}).get("env_steps_per_s")
    doc["c_engine_all_threads_env_steps_per_s"] = c_rate
    doc["c_engine_threads"] = (c.get("all_threads") or {}).get("nthread")

    def ratio_of(best: dict[str, Any] | None) -> float | None:
        return best["env_steps_per_s"] / c_rate if best and c_rate else None

    row_keys = ("batch", "env_steps_per_s", "run_s", "lower_s", "compile_s", "program_source")
    doc["side_by_side"] = {
        p: {
            "best": d.get("best"),
            "compile_s": d.get("compile_s"),
            "ratio_vs_c_engine_all_threads": ratio_of(d.get("best")),
            "per_batch": [{k: r[k] for k in row_keys} for r in d.get("per_batch", [])],
            "skipped": d.get("skipped", []),
            "errors": d.get("errors", {}),
        }
        for p, d in runs.items()
    }
    f32, f64 = (doc["side_by_side"].get(p, {}).get("best") for p in ("float32", "float64"))
    if f32 and f64:
        doc["float64_over_float32"] = f64["env_steps_per_s"] / f32["env_steps_per_s"]
    first = runs.get("float32") or next(iter(runs.values()), {})
    doc["solver"] = first.get("solver")
    doc["precision"] = list(runs)
    doc["compile_s"] = first.get("compile_s")
    doc["env_steps_per_s"] = (first.get("best") or {}).get("env_steps_per_s")
    doc["run_s"] = sum(v for d in runs.values() for k, v in d.get("section_s", {}).items() if k != "compile_phase")
    doc["status"] = "cut" if "cut" in doc or any(d.get("skipped") for d in runs.values()) else "done"
    for d in runs.values():
        for row in d.get("per_batch", []):
            row.pop("runs_s", None)
    b = lambda p: doc["side_by_side"].get(p, {}).get("best") or {}  # noqa: E731
    ratio = doc["side_by_side"].get("float32", {}).get("ratio_vs_c_engine_all_threads")
    doc["summary"] = (
        f"float32 {b('float32').get('env_steps_per_s', float('nan')):.3g} env-steps/s at {b('float32').get('batch')}"
        f" worlds, float64 {b('float64').get('env_steps_per_s', float('nan')):.3g} at {b('float64').get('batch')};"
        f" C engine {c_rate or float('nan'):.3g} on {doc['c_engine_threads']} threads"
        f" ({ratio or float('nan'):.3g}x); compile {doc['compile_s'] or float('nan'):.1f} s"
    )
    return doc


def part_montecarlo(ctx: dict[str, Any]) -> dict[str, Any]:
    """``objimp montecarlo montecarlo_gpu.toml`` into ``DIR/montecarlo``, then its program
    compiled again from the persistent cache (a second run's compile)."""
    from objimp_jax import runtime
    from objimp_jax.experiments import batched, config, montecarlo

    cfg = config.parse_montecarlo(raw_config("montecarlo", ctx["rehearsal"]), CONFIGS["montecarlo"])
    job, doc = _run_job(ctx, montecarlo.run_montecarlo, cfg, "montecarlo", cfg.n_worlds, lambda j: j["physics_steps"])
    doc["finished_s_after_command_start"] = now() - ctx["t0"]
    doc["pass_rate"], doc["n_diverged"] = job["pass_rate"], job["n_diverged"]
    with runtime.precision(cfg.common.precision) as dtype:  # the second compile: a fresh program object
        runner = montecarlo.make_runner(cfg, dtype)
        chunk = batched.chunk_size(cfg.common.chunk, cfg.n_worlds, runner.world_bytes)
        idx = np.arange(min(chunk, cfg.n_worlds))
        draws = [montecarlo.sample_world(cfg, runner.scene.k, int(w), runner.scene.n_joints) for w in idx]
        args = runner.program_args(montecarlo.world_batch(cfg, runner, runner.controller(), draws, idx))
        programs.forget()  # what a second run of the command, a new process, would read
        t = now()
        prog = runner.compile(args)
        doc["second_compile"] = {**prog.record(), "wall_s": now() - t}
    doc["summary"] = (
        f"{cfg.n_worlds} worlds in {doc['wall_s']:.1f} s ({doc['finished_s_after_command_start']:.1f} s after the "
        f"command's start), pass rate {job['pass_rate']:.3f}, {doc['env_steps_per_s']:.3g} env-steps/s; compile "
        f"{doc['compile_s']:.1f} s, second compile {doc['second_compile']['wall_s']:.1f} s "
        f"({doc['second_compile']['source']})"
    )
    return doc


def part_sweep(ctx: dict[str, Any]) -> dict[str, Any]:
    """``objimp sweep sweep_gpu.toml`` into ``DIR/sweep``."""
    from objimp_jax.experiments import config, sweep

    where = CONFIGS["sweep"]
    cfg = config.parse_sweep(raw_config("sweep", ctx["rehearsal"]), where, config_path(where).parent)
    job, doc = _run_job(ctx, sweep.run_sweep, cfg, "sweep", None, lambda j: max(j["physics_steps"]))
    doc["n_pass"] = job["n_pass"]
    doc["summary"] = (
        f"{job['n_configurations']} configurations in {doc['wall_s']:.1f} s, {job['n_pass']} pass, "
        f"{doc['env_steps_per_s']:.3g} env-steps/s; compile {doc['compile_s']:.1f} s"
    )
    return doc


def _run_job(
    ctx: dict[str, Any], run: Callable, cfg: Any, folder: str, n: int | None, steps_of: Callable
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A chunked job ``run(cfg, DIR/folder)``, stopped between chunks at the budget's end, and
    its part's numbers (:func:`_job_doc`; ``n`` worlds, else the job's configurations)."""
    from objimp_jax.experiments import chunks

    t0 = now()
    with chunks.time_limit(ctx["deadline"]):
        job = run(cfg, ctx["out"] / folder)
    n = job["n_configurations"] if n is None else n
    return job, _job_doc(job, n, steps_of(job), job["timings"], now() - t0)


def _job_doc(job: dict[str, Any], n: int, steps: int, timings: dict[str, Any], wall_s: float) -> dict[str, Any]:
    """The part's numbers of a chunked job: worlds, compile and run seconds, env-steps/s of the
    chunks run in this call (padding included), programs by source."""
    run_s = max(timings["wall_s"] - timings["compile_s"], 1e-9)
    worlds_run = timings["chunks_run"] * timings["chunk_size"]
    return {
        "status": "done",
        "n_worlds": n,
        "physics_steps_per_world": steps,
        "precision": job["config"].get("precision", "float64"),
        "solver": job["config"].get("solver", "the experiment's"),
        "compile_s": timings["compile_s"],
        "run_s": run_s,
        "wall_s": wall_s,
        "job_total_s": timings["total_s"],
        "chunks": {k: timings[k] for k in ("chunks", "chunks_run", "chunks_reused", "chunk_size")},
        "env_steps_per_s": worlds_run * steps / run_s if worlds_run else None,
        "programs": job["programs"],
        "programs_by_source": _from_cache(job["programs"]),
        **({} if job["programs"] else {"programs_note": "none compiled: an earlier part's, still in memory"}),
        "job_summary": {k: v for k, v in job.items() if k in ("pass_rate", "pass_rate_ci", "n_pass", "n_diverged")},
    }


def part_tune(ctx: dict[str, Any]) -> dict[str, Any]:
    """``objimp tune tune_fig4_gpu.toml`` into ``DIR/tune``, checkpointed after every
    gradient iteration in ``DIR/tune_checkpoint/``, stopped at the budget."""
    from objimp_jax.tuning import config, tune

    cfg = config.parse_tune(raw_config("tune", ctx["rehearsal"]), CONFIGS["tune"])
    ck = ctx["out"] / "tune_checkpoint"
    before = 0
    if (ck / "gradient.npz").exists():
        with np.load(ck / "gradient.npz") as z:
            before = int(z["next_iteration"])
    t0 = now()
    job = tune.run_tune(cfg, ctx["out"] / "tune", checkpoint=ck, deadline=ctx["deadline"])
    hist = job["gradient"]["history"] if job.get("complete") else job["history"]
    done = len(hist)
    grad_compile = sum(r["trace_s"] + r["compile_s"] for r in job["programs"] if r["name"] == "tune-gradient")
    ran = done - before
    wall = hist[-1]["wall_s"] - (hist[before - 1]["wall_s"] if before else 0.0) if ran > 0 else 0.0
    run_s = max(wall - grad_compile, 1e-9)
    doc = {
        "status": "done" if job.get("complete") else "cut",
        "stopped_before": job.get("stopped_before"),
        "precision": job["precision"],
        "solver": job["solver"],
        "iterations": cfg.iterations,
        "iterations_done": done,
        "iterations_this_call": ran,
        "n_train_worlds": cfg.n_train,
        "physics_steps_per_world": job["physics_steps"],
        "tangents_per_rollout": job.get("tangents_per_rollout") or job["gradient"]["tangents_per_rollout"],
        "compile_s": job["timings"]["compile_s"],
        "gradient_run_s": run_s if ran > 0 else None,
        "s_per_iteration": run_s / ran if ran > 0 else None,
        "wall_s": now() - t0,
        "env_steps_per_s": ran * cfg.n_train * job["physics_steps"] / run_s if ran > 0 else None,
        "objective": [h["objective"] for h in hist],
        "programs": job["programs"],
        "programs_by_source": _from_cache(job["programs"]),
    }
    if job.get("complete"):
        doc["heldout_pass_rate"] = job["heldout_pass_rate"]
    obj = f", objective {hist[0]['objective']:.4g} -> {hist[-1]['objective']:.4g}" if hist else ""
    doc["summary"] = (
        f"{done}/{cfg.iterations} iterations ({ran} in this call"
        + (f", {doc['s_per_iteration']:.2f} s each" if ran > 0 else "")
        + f"){obj}; compile {doc['compile_s']:.1f} s"
        + ("" if job.get("complete") else f"; stopped before {job['stopped_before']}")
    )
    return doc


PART_FNS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "bench": part_bench, "montecarlo": part_montecarlo, "sweep": part_sweep, "tune": part_tune,
}  # fmt: skip


# ------------------------------------------------------------------------------- the run


def check_args(out: str | None, budget: float | None, keep: str | None, resume: str | None) -> tuple:
    """The folders, budget and tarball of a run, refused with one line before anything runs."""
    if not out:
        raise ObjimpError("--evidence needs --out DIR (a folder: the parts' results, resumable)")
    b = DEFAULT_BUDGET_S if budget is None else budget
    if not (math.isfinite(b) and b > 0):
        raise ObjimpError(f"--budget: expected a positive number of seconds, got {budget}")
    out_p = outputs.check_output_dir(out, "bench")
    keep_p = outputs.check_output_dir(keep, "bench", "--keep") if keep else out_p / "keep"
    res_p = None
    if resume:
        res_p = pathlib.Path(resume)
        if not res_p.is_file():
            raise ObjimpError(f"--resume {resume}: no such file (the {TARBALL} of an earlier run)")
    return out_p, float(b), keep_p, res_p


def unpack(tarball: pathlib.Path, out: pathlib.Path) -> None:
    """Unpack an earlier run's tarball into ``out`` (its members must lie inside it)."""
    try:
        with tarfile.open(tarball, "r:gz") as tf:
            for m in tf.getmembers():
                parts = pathlib.PurePosixPath(m.name).parts
                if m.name.startswith("/") or ".." in parts or not (m.isfile() or m.isdir()):
                    raise ObjimpError(f"--resume {tarball}: unsafe member {m.name!r}")
            tf.extractall(out, filter="data")
    except (tarfile.TarError, OSError) as e:
        raise ObjimpError(f"--resume {tarball}: not a readable tarball ({type(e).__name__})") from None


def pack(out: pathlib.Path, keep: pathlib.Path, docs: dict[str, dict[str, Any]], doc: dict[str, Any]) -> list[str]:
    """Write the files to carry back into ``keep``: every part's JSON, ``evidence.json`` and
    :data:`TARBALL` (``out`` without the keep folder, each file under 4 MiB, the whole
    under :data:`MAX_FILE_BYTES`: the chunks' results dropped first where it would not fit)."""
    keep.mkdir(parents=True, exist_ok=True)
    small = 4 * 2**20
    files = [p for p in sorted(out.rglob("*")) if p.is_file() and keep not in p.parents and p.stat().st_size < small]
    for drop in (None, "chunks", "results"):
        if drop:
            files = [p for p in files if drop not in p.relative_to(out).as_posix()]
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tf:
            for p in files:
                tf.add(p, p.relative_to(out).as_posix())
        if buf.tell() <= MAX_FILE_BYTES:
            break
    outputs.write_bytes(keep / TARBALL, buf.getvalue())
    names = [TARBALL]
    for name, d in docs.items():
        outputs.write_text(keep / f"{name}.json", _dumps(d))
        names.append(f"{name}.json")
    outputs.write_text(keep / "evidence.json", _dumps(doc))
    return [*names, "evidence.json"]


def _dumps(doc: Any) -> str:
    from objimp_jax.experiments import tables

    return json.dumps(tables.jsonable(doc), indent=2, default=str) + "\n"


def targets(docs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Issue 30's targets, each ``[value, met]`` where its part measured it."""
    t: dict[str, Any] = {}
    b, mc = docs.get("bench", {}), docs.get("montecarlo", {})
    f32 = (b.get("side_by_side") or {}).get("float32") or {}
    if (f32.get("best") or {}).get("env_steps_per_s"):
        v = f32["best"]["env_steps_per_s"]
        t["env_steps_per_s_ge_6M"] = [v, v >= 6e6]
    if f32.get("ratio_vs_c_engine_all_threads"):
        v = f32["ratio_vs_c_engine_all_threads"]
        t["ratio_vs_c_engine_all_threads_ge_10"] = [v, v >= 10]
    if f32.get("compile_s"):
        t["compile_le_30s"] = [f32["compile_s"], f32["compile_s"] <= 30]
    if mc.get("status") == "done":
        t["montecarlo_4096_worlds_le_60s_wall"] = [mc["wall_s"], mc["wall_s"] <= 60]
        t["second_compile_le_5s"] = [mc["second_compile"]["wall_s"], mc["second_compile"]["wall_s"] <= 5]
    return t


def overview(common: dict[str, Any], docs: dict[str, dict[str, Any]], elapsed_s: float) -> dict[str, Any]:
    """``evidence.json``: the machine, each part's status and summary line, the targets."""
    return {**common, "elapsed_s": elapsed_s, "parts": {k: v.get("status") for k, v in docs.items()},
            "summaries": {k: v.get("summary") for k, v in docs.items()}, "targets": targets(docs)}  # fmt: skip


def run_evidence(
    out: str, budget_s: float | None = None, keep: str | None = None, resume: str | None = None, rehearsal: bool = False
) -> dict[str, Any]:
    """Run the parts (see the module docstring) into ``out`` within ``budget_s`` seconds from
    this call; returns ``evidence.json``'s document."""
    from objimp_jax.experiments import chunks

    t0 = now()
    out_p, budget, keep_p, res_p = check_args(out, budget_s, keep, resume)
    out_p.mkdir(parents=True, exist_ok=True)
    if res_p is not None:
        unpack(res_p, out_p)
    events = XlaCacheEvents()
    dev = jax.devices()[0]
    common = {
        "device": device_name(dev),
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "versions": backends.versions(),
        "commit": commit(),
        "rehearsal": rehearsal,
        "budget_s": budget,
        "program_cache": "on" if programs.cache_dir() is not None else "off",
    }
    ctx = {"out": out_p, "t0": t0, "deadline": t0 + budget, "budget_s": budget, "rehearsal": rehearsal,
           "late_compiles": False}  # fmt: skip
    docs: dict[str, dict[str, Any]] = {}
    log(f"objimp bench --evidence on {common['device']}: {', '.join(PARTS)} within {budget:.0f} s -> {out_p}")
    for name in PARTS:
        path = out_p / f"{name}.json"
        prev = json.loads(path.read_text()) if path.is_file() else None
        if prev and prev.get("status") == "done" and prev.get("rehearsal") == rehearsal:
            docs[name] = prev
            log(f"evidence: {name} done in an earlier call: {prev.get('summary', '')}")
            continue
        started = now() - t0
        events.mark()
        if now() >= ctx["deadline"] - (0.0 if rehearsal else MIN_PART_S):
            d: dict[str, Any] = {"status": "skipped", "why": "no time left in the budget"}
        else:
            try:
                d = PART_FNS[name](ctx)
            except chunks.OutOfTime as e:
                d = {"status": "cut", "why": f"time budget: {e}"}
            except Exception as e:  # a part's failure is recorded; the next part runs
                traceback.print_exc()
                d = {"status": "failed", "error": f"{type(e).__name__}: {str(e)[:800]}"}
        d = {"part": name, **common, **d, "started_s_after_command_start": started,
             "part_wall_s": now() - t0 - started, "xla_cache": events.since_mark(),
             "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}  # fmt: skip
        d.setdefault("summary", d.get("why") or d.get("error", ""))
        outputs.write_text(path, _dumps(d))
        docs[name] = d
        log(f"evidence: {name} {d['status']} ({d['part_wall_s']:.1f} s): {d['summary']}")
        pack(out_p, keep_p, docs, overview(common, docs, now() - t0))
    doc = overview(common, docs, now() - t0)
    kept = pack(out_p, keep_p, docs, doc)
    if doc["targets"]:
        log(
            "evidence: targets "
            + ", ".join(f"{k} {'met' if m else 'MISSED'} ({v:.3g})" for k, (v, m) in doc["targets"].items())
        )
    log(f"evidence: keep these {len(kept)} files of {keep_p}: {', '.join(kept)}")
    doc["late_compiles"] = ctx["late_compiles"]
    return doc


def main_from_args(args: argparse.Namespace) -> int:
    """``objimp bench --evidence``: the arguments of its parser (``objimp_jax.cli``)."""
    doc = run_evidence(args.out, args.budget, args.keep, args.resume, args.rehearsal)
    if doc["late_compiles"]:  # compilations of skipped sections still run on worker threads: leave now
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0
