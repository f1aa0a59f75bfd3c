"""Worlds no controller can pass (experiments/feasibility.py): the contact-force offset of
a world's sensor biases and mass error, the rule, the oracle's draws, and the Monte Carlo
summary that reports those worlds apart."""

from __future__ import annotations

import numpy as np
import pytest

from objimp_jax import metrics
from objimp_jax.experiments import feasibility, montecarlo
from objimp_jax.plant import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene("dual_bar_scale", coulomb_scale=0.0)


def _draw(bias, mass=1.0, model=1.0):
    return {"wrench_bias": np.asarray(bias, float), "object_mass_scale": np.asarray(mass),
            "model_mass_scale": np.asarray(model)}  # fmt: skip


def test_the_offset_is_the_sum_of_the_biases_along_world_z_and_the_mass_error(scene):
    R = feasibility.sensor_rotations(scene)
    assert R.shape == (2, 3, 3)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", R, R), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-9)
    up = np.stack([Ri.T @ np.array([0.0, 0.0, 1.0]) for Ri in R])  # world +Z in each sensor's frame
    off = feasibility.contact_force_offset(scene, [_draw(0.3 * up), _draw([0.3 * up[0], -0.3 * up[1]])])
    np.testing.assert_allclose(off, [0.6, 0.0], atol=1e-9)  # two alike add up, opposite ones cancel
    side = np.stack([Ri.T @ np.array([1.0, 0.0, 0.0]) for Ri in R])
    np.testing.assert_allclose(feasibility.contact_force_offset(scene, [_draw(2.0 * side)]), 0.0, atol=1e-9)
    m = float(scene.nominal.obj.mass)
    dm = feasibility.contact_force_offset(scene, [_draw(np.zeros((2, 3)), mass=1.004, model=1.0)])
    np.testing.assert_allclose(dm, m * 0.004 * feasibility.G, rtol=1e-12)


def test_the_rule_marks_a_world_at_the_tolerance_and_free_motion_has_none(scene):
    R = feasibility.sensor_rotations(scene)
    up = np.stack([Ri.T @ np.array([0.0, 0.0, 1.0]) for Ri in R])
    tol = metrics.FORCE_TOL
    draws = [_draw(0.5 * (tol - 1e-6) * up), _draw(0.5 * tol * up), _draw(-0.4 * up)]
    f = feasibility.infeasible_worlds("contact", scene, draws)
    assert f["infeasible"].tolist() == [False, True, True] and "0.5 N" in f["rule"]
    free = feasibility.infeasible_worlds("free", scene, draws)
    assert not free["infeasible"].any() and free["rule"] is None


def test_the_oracle_removes_the_biases_and_the_mass_error_only():
    d = {**_draw(np.ones((2, 3)), mass=1.003, model=0.999), "wrench_std": np.asarray(0.05)}
    o = feasibility.oracle_draws(d)
    assert np.all(o["wrench_bias"] == 0) and float(o["model_mass_scale"]) == 1.003
    assert float(o["wrench_std"]) == 0.05 and np.all(d["wrench_bias"] == 1.0)  # the world's own draw is kept


def test_summaries_report_the_infeasible_worlds_apart():
    cols = {
        "pass_contact_force": np.array([True, True, False, False, True]),
        "pass": np.array([True, True, False, False, False]),
        "diverged": np.array([False, False, False, False, True]),
        "near_singular": np.zeros(5, bool),
        "torque_saturated": np.zeros(5, bool),
    }
    inf = np.array([False, False, True, False, False])
    s = montecarlo.summarize(cols, inf)
    assert s["n_pass"] == 2 and s["n_worlds"] == 5  # the overall figures count every world
    assert s["feasible"]["n_worlds"] == 4 and s["feasible"]["n_pass"] == 2 and s["feasible"]["pass_rate"] == 0.5
    assert s["infeasible"]["n_worlds"] == 1 and s["infeasible"]["n_pass"] == 0
    assert s["feasible"]["per_bound"]["contact_force"]["n_pass"] == 2  # the diverged world fails every bound
    assert s["feasible"]["pass_rate_ci"] == list(montecarlo.wilson(2, 4))
    none = feasibility.split_summary(np.ones(3, bool), np.zeros(3, bool), montecarlo.wilson)
    assert none["infeasible"] == {"n_worlds": 0, "n_pass": 0, "pass_rate": None, "pass_rate_ci": [0.0, 1.0]}
