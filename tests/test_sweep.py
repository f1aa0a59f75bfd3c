"""Sweep and Monte Carlo end to end on a tiny horizon: one compiled batched rollout (two
worlds per chunk, 0.1 s of a figure-4 start) shared by every test of the module."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from experiments import config, montecarlo, sweep

pytestmark = pytest.mark.slow

COMMON = """
experiment = "fig4"
duration = 0.1
precision = "float64"
chunk = 2
[move]
dp = [0.0, 0.0, -0.01]
t0 = 0.02
T = 0.05
"""
SWEEP = (
    COMMON
    + """
[axes]
object_mass_scale = [1.0, 1.3, 0.8]
"""
)
MC = (
    COMMON.replace("chunk = 2", "chunk = 2\nn_worlds = 3\nseed = 7")
    + """
[uncertain]
object_mass_scale = {low = 0.8, high = 1.3}
wrench_std = {low = 0.0, high = 0.5}
wrench_bias = {dist = "normal", mean = 0.0, std = 0.2, low = -0.5, high = 0.5}
q_std = {low = 0.0, high = 1e-4}
"""
)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    cfg = config.parse_sweep(config.tomllib.loads(SWEEP))
    return cfg, out, sweep.run_sweep(cfg, out)


def test_sweep_writes_one_row_per_configuration(swept):
    _, out, doc = swept
    rows = _rows(out / "results.csv")
    assert len(rows) == 3 and doc["n_configurations"] == 3
    assert [float(r["object_mass_scale"]) for r in rows] == [1.0, 1.3, 0.8]
    for col in ("pos_err_max_m_z", "int_force_max_N_y", "pass_pos_err", "pass_int_force", "pass", "diverged"):
        assert col in rows[0]
    # The heavier true bar (unknown to the controller) sags more than the nominal one.
    z = [float(r["pos_err_max_m_z"]) for r in rows]
    assert z[1] > z[0] > 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["config"]["experiment"] == "fig4" and "jax" in meta["versions"] and meta["timings"]["chunks"] == 2
    assert (out / "sweep.png").stat().st_size > 1000


def test_sweep_resumes_and_refuses_a_changed_config(swept):
    cfg, out, _ = swept
    before = (out / "results.csv").read_text()
    doc = sweep.run_sweep(cfg, out)
    assert doc["timings"]["chunks_run"] == 0 and doc["timings"]["chunks_reused"] == 2
    assert (out / "results.csv").read_text() == before
    changed = config.parse_sweep(config.tomllib.loads(SWEEP.replace("0.8]", "0.9]")))
    with pytest.raises(config.ObjimpError, match="different config"):
        sweep.run_sweep(changed, out)
    assert (out / "results.csv").read_text() == before


def test_montecarlo_summary_and_determinism(tmp_path):
    cfg = config.parse_montecarlo(config.tomllib.loads(MC))
    a = montecarlo.run_montecarlo(cfg, tmp_path / "a")
    assert a["n_worlds"] == 3 and 0.0 <= a["pass_rate"] <= 1.0
    lo, hi = a["pass_rate_ci"]
    assert lo <= a["pass_rate"] <= hi
    assert set(a["per_bound"]) == {"pos_err", "int_force", "int_moment"}
    assert "0.5" in a["metrics"]["pos_err_max_m_z"]["quantiles"] and a["n_diverged"] == 0
    rows = _rows(tmp_path / "a" / "results.csv")
    assert len(rows) == 3 and len({r["object_mass_scale"] for r in rows}) == 3
    worst = json.loads((tmp_path / "a" / "worst_1.json").read_text())
    assert worst["seed"] == 7 and "object_mass_scale" in worst["parameters"]
    assert (tmp_path / "a" / "metrics.png").exists()
    # Same config and seed, fresh folder: identical per-world results.
    montecarlo.run_montecarlo(cfg, tmp_path / "b")
    assert _rows(tmp_path / "b" / "results.csv") == rows
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert np.isclose(s["pass_rate"], a["pass_rate"])
