"""``objimp bench --evidence --rehearsal`` end to end on the CPU: every part of the GPU call at
tiny sizes (its bench part is ``objimp bench --quick``'s sections in float32 on 2 worlds of
0.25 s, whose JSON has the documented keys with positive, finite numbers), the files it
keeps, and a second call resumed from its tarball; the command's refusals; the time limit of
chunked jobs.

The command runs in a subprocess: it sets JAX's precision for itself (float32, float64), which
must not leak into the other tests' float64 session.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys
import tarfile
import time

import numpy as np
import pytest

# objimp bench --quick in a subprocess; its tune part compiles the programs of test_tune_gradient.py,
# which runs after it on the same worker (one xdist group) and reads them from the program cache.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("tune_programs")]

ROOT = pathlib.Path(__file__).resolve().parents[1]
PARTS = ("bench", "montecarlo", "sweep", "tune")


def _positive(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def _objimp(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")
    env["JAX_PLATFORMS"] = "cpu"
    cmd = [sys.executable, "-m", "objimp_jax.cli", *args]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    base = tmp_path_factory.mktemp("evidence")
    t = time.perf_counter()
    # A budget that a loaded 2-core machine does not overrun: every part is expected done.
    proc = _objimp("bench", "--device", "cpu", "--evidence", "--rehearsal", "--out", str(base / "ev"),
                   "--keep", str(base / "keep"), "--budget", "3000")  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    print(f"rehearsal: {time.perf_counter() - t:.1f} s")  # shown with -s: its cost in the suite
    return base, proc.stdout


@pytest.fixture(scope="module")
def quick_doc(rehearsal):
    base, stdout = rehearsal
    return json.loads((base / "ev" / "bench_float32.json").read_text()), stdout


def test_quick_bench_writes_the_documented_keys(quick_doc):
    doc, _ = quick_doc
    for key in (
        "device",
        "law_in_loop",
        "best",
        "cpu_batch_env_steps_per_s",
        "cpu_threads",
        "ratio_vs_cpu_batch",
        "compile_s",
        "per_batch",
        "versions",
        "date",
        "solver",
    ):
        assert key in doc, key
    assert doc["law_in_loop"] is True
    assert isinstance(doc["device"], str) and doc["device"]
    assert doc["platform"] == "cpu" and doc["quick"] is True
    assert {"jax", "mujoco", "mujoco-mjx"} <= set(doc["versions"])
    assert doc["solver"]["iterations"] >= 1 and doc["solver"]["ls_iterations"] >= 1


def test_quick_bench_numbers_are_positive_and_finite(quick_doc):
    doc, _ = quick_doc
    assert doc["per_batch"], "no batch was measured"
    for row in doc["per_batch"]:
        assert {"batch", "env_steps_per_s", "run_s"} <= set(row)
        assert isinstance(row["batch"], int) and row["batch"] >= 1
        assert _positive(row["env_steps_per_s"]) and _positive(row["run_s"])
        assert row["diverged_worlds"] == 0
    best = doc["best"]
    assert best["batch"] in [r["batch"] for r in doc["per_batch"]]
    assert best["env_steps_per_s"] == max(r["env_steps_per_s"] for r in doc["per_batch"])
    for key in ("cpu_batch_env_steps_per_s", "cpu_single_thread_env_steps_per_s", "ratio_vs_cpu_batch", "compile_s"):
        assert _positive(doc[key]), key
    assert isinstance(doc["cpu_threads"], int) and doc["cpu_threads"] >= 1
    tick = doc["controller_tick"]
    assert _positive(tick["object_module_us"]) and _positive(tick["arm_module_us"])
    assert tick["paper_object_period_us"] == pytest.approx(2200.0)


def test_quick_bench_c_loop_matches_the_reference_loop(quick_doc):
    """The batched C-engine loop is the closed loop of ``c_loop.run_c``, world for world."""
    doc, _ = quick_doc
    assert doc["c_engine"]["check_against_run_c"]["max_abs_obj_pos_diff_m"] < 1e-6


def test_quick_bench_prints_a_table(quick_doc):
    _, stdout = quick_doc
    assert "env-steps/s" in stdout and "best: batch" in stdout


def test_rehearsal_runs_every_part_and_writes_its_json(rehearsal):
    base, stdout = rehearsal
    for name in PARTS:
        d = json.loads((base / "ev" / f"{name}.json").read_text())
        assert d["status"] == "done", (name, d.get("error"), d.get("why"))
        assert d["rehearsal"] is True and d["platform"] == "cpu" and d["device"]
        assert {"jax", "jaxlib", "mujoco", "mujoco-mjx"} <= set(d["versions"]) and "commit" in d
        assert d["solver"] and d["precision"]
        assert _positive(d["env_steps_per_s"]), name
        assert d["compile_s"] is not None and "xla_cache" in d
        assert f"evidence: {name} done" in stdout
    bench = json.loads((base / "ev" / "bench.json").read_text())
    assert set(bench["side_by_side"]) == {"float32", "float64"}
    assert _positive(bench["c_engine_all_threads_env_steps_per_s"])
    mc = json.loads((base / "ev" / "montecarlo.json").read_text())
    assert mc["n_worlds"] == 4 and mc["chunks"]["chunks_run"] == 2
    # The bench measures the jobs' own program: the Monte Carlo runs the float64 bench's,
    # which the bench compiled (or read from the cache of the session, where a test had).
    assert mc["programs_by_source"] == {"traced": 0, "cache": 0, "memory": 1}
    rows = bench["side_by_side"]["float64"]["per_batch"]
    assert len(rows) == 1 and rows[0]["batch"] == 2 and rows[0]["program_source"] in ("traced", "cache")
    assert mc["second_compile"]["source"] == "cache"  # a second run's program comes from the cache
    tune = json.loads((base / "ev" / "tune.json").read_text())
    assert tune["iterations_done"] == tune["iterations"] == 3 and _positive(tune["s_per_iteration"])


def test_rehearsal_keeps_few_small_files_and_resumes_from_them(rehearsal, tmp_path):
    base, stdout = rehearsal
    kept = sorted(p.name for p in (base / "keep").iterdir())
    assert len(kept) <= 8 and all((base / "keep" / k).stat().st_size <= 16 * 2**20 for k in kept)
    assert "evidence.tar.gz" in kept and "evidence.json" in kept and f"keep these {len(kept)} files" in stdout
    with tarfile.open(base / "keep" / "evidence.tar.gz") as tf:
        names = set(tf.getnames())
    assert {f"{n}.json" for n in PARTS} | {"tune_checkpoint/gradient.npz", "montecarlo/summary.json"} <= names
    # A fresh folder, the tarball unpacked: every part is done already, nothing runs again.
    proc = _objimp("bench", "--device", "cpu", "--evidence", "--rehearsal", "--out", str(tmp_path / "ev"),
                   "--resume", str(base / "keep" / "evidence.tar.gz"), "--budget", "3000")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in PARTS:
        assert f"evidence: {name} done in an earlier call" in proc.stdout
    assert (tmp_path / "ev" / "keep" / "evidence.tar.gz").is_file()


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--budget", "0"], "--budget"), (["--budget", "nan"], "--budget"), (["--resume", "missing.tar.gz"], "--resume")],
)
def test_evidence_refuses_bad_arguments_in_one_line(tmp_path, capsys, extra, message):
    from objimp_jax import cli

    assert cli.main(["bench", "--evidence", "--out", str(tmp_path / "ev"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("objimp: error: ") and message in err[0]
    assert not (tmp_path / "ev").exists()


def test_evidence_refuses_an_out_that_is_a_file(tmp_path, capsys):
    from objimp_jax import cli

    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["bench", "--evidence", "--out", str(f)]) == 2
    assert capsys.readouterr().err.startswith("objimp: error: --out")
    assert cli.main(["bench", "--rehearsal"]) == 2


def test_chunked_jobs_stop_between_chunks_at_their_time_limit(tmp_path):
    """No chunk starts past the limit; the chunks done stay on disk and a rerun resumes."""
    from objimp_jax.experiments import chunks

    ran = []

    def run_chunk(idx):
        ran.append(idx[0])
        return {"x": np.asarray(idx, float)}

    with chunks.time_limit(time.perf_counter() - 1.0), pytest.raises(chunks.OutOfTime):
        chunks.run_chunks(tmp_path, 4, 2, run_chunk, "test")
    assert ran == [] and not (tmp_path / "chunks").exists()
    res, t = chunks.run_chunks(tmp_path, 4, 2, run_chunk, "test")
    np.testing.assert_array_equal(res["x"], [0, 1, 2, 3])
    with chunks.time_limit(time.perf_counter() - 1.0):  # every chunk on disk: nothing to start
        res, t = chunks.run_chunks(tmp_path, 4, 2, run_chunk, "test")
    assert t["chunks_reused"] == 2 and t["chunks_run"] == 0
