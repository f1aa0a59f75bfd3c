"""``objimp bench --device cpu --quick`` end to end: it runs, and its JSON has the documented keys
with positive, finite numbers.

The benchmark runs in a subprocess: it sets JAX's precision for itself (float32), which must
not leak into the other tests' float64 session.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # objimp bench --quick in a subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _positive(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def quick_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    env = dict(os.environ)
    env.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")
    env["JAX_PLATFORMS"] = "cpu"
    cmd = [sys.executable, "-m", "objimp_jax.cli", "bench", "--device", "cpu", "--quick", "--out", str(out)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout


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
    """The batched C-engine loop is the closed loop of ``rollout.run_c``, world for world."""
    doc, _ = quick_doc
    assert doc["c_engine"]["check_against_run_c"]["max_abs_obj_pos_diff_m"] < 1e-6


def test_quick_bench_prints_a_table(quick_doc):
    _, stdout = quick_doc
    assert "env-steps/s" in stdout and "best: batch" in stdout
