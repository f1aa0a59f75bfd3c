"""The forward-mode gradient of the tuning objective through the MJX closed loop, against
central finite differences of the same objective (float64, a very short horizon), with
the one-Newton-step solver the demo tunes with (its compile is the cheapest; the default
solver's ``while_loop`` path was checked the same way, see ``tuning/README.md``); then a
real ``objimp tune`` of the same problem, whose gradient program is this module's (one
compile for both), improving its objective through MJX."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from objimp_jax import programs
from objimp_jax.experiments import batched, config, montecarlo, paper
from objimp_jax.plant import load_scene
from objimp_jax.tuning import evaluate, objective, space

pytestmark = pytest.mark.slow

RAW = dict(
    experiment="fig4", duration=0.01, precision="float64", chunk=2, n_worlds=2, seed=3, solver="newton1",
    move=dict(dp=[0.0, 0.0, -0.005], t0=0.0, T=0.01),
    uncertain=dict(object_mass_scale=dict(low=0.8, high=1.3), wrench_std=dict(low=0.0, high=0.5)),
)  # fmt: skip
NAMES = ["kp_trans", "kv_trans", "q_weights"]


@pytest.fixture(scope="module")
def problem():
    with batched.precision("float64") as dtype:
        mc = config.parse_montecarlo(RAW)
        exp = config.experiment_of(mc.common)
        gains = {**exp.gains, "kp": 300.0, "kv": 5.0, "q_weights": (1.0, 2.0)}
        exp = dataclasses.replace(exp, gains=gains, solver="newton1")
        scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
        base = paper.make_gains(exp, scene, dtype=dtype)
        sp = space.make_space(NAMES, scene.grasps)
        spec = objective.ObjectiveSpec(temperature=0.05)
        assert exp.solver == "newton1"
        prob = evaluate.Problem(exp, dtype, sp, spec, base, programs.FAST_COMPILER_OPTIONS)
        draws = [montecarlo.sample_world(mc, scene.k, w) for w in range(2)]
        worlds = montecarlo.world_batch(mc, prob.runner, prob.runner.controller(), draws, np.arange(2))
        theta = sp.theta_of(base)
        yield prob, worlds, theta, prob.value_and_jacobian(theta, worlds)


def test_forward_gradient_matches_central_differences(problem):
    prob, worlds, theta, r = problem
    with batched.precision("float64"):
        h = 1e-4
        fd = np.zeros_like(r["jac"])
        for j in range(len(theta)):
            e = np.zeros_like(theta)
            e[j] = h
            fd[:, j] = (
                prob.value_and_jacobian(theta + e, worlds)["J"] - prob.value_and_jacobian(theta - e, worlds)["J"]
            ) / (2 * h)
    assert np.all(np.isfinite(r["jac"])) and np.abs(fd).max() > 1e-2  # the objective does depend on the gains
    # Every entry within 2e-5 of the world's largest partial derivative (measured: 4e-6; the
    # finite differences themselves carry ~1e-6 of truncation and solver residue).
    tol = 2e-5 * np.abs(fd).max(axis=1, keepdims=True)
    assert np.all(np.abs(r["jac"] - fd) <= tol)
    # The two worlds differ (object mass, noise), and so do their gradients.
    assert not np.allclose(r["jac"][0], r["jac"][1], rtol=1e-3)


def test_surrogate_bounds_the_true_peak_of_the_rollout(problem):
    prob, _, _, r = problem
    n_terms = prob.n_windows * (3 + 2 * 6)  # position (3), internal force and moment (2 arms x 6)
    assert np.all(r["J"] >= r["peak"] - 1e-12)
    assert np.all(r["J"] <= r["peak"] + prob.spec.temperature * np.log(n_terms) + 1e-12)
    # The true metrics ride along: the normalised peak is the worst bounded quantity.
    m = r["metrics"]
    worst = np.maximum(
        np.max(m["pos_err_max_m"], -1) / 1e-3,
        np.maximum(np.max(m["int_force_max_N"], -1), np.max(m["int_moment_max_Nm"], -1)),
    )
    np.testing.assert_allclose(r["peak"], worst, rtol=1e-5)
    assert not np.any(m["pass"])  # kp = 300 misses the 1 mm bound already in 10 ms


# The same problem as a config of objimp tune: start gains, move, worlds, tuned names,
# objective, solver and compile setting as above (so its gradient program is the one
# compiled for the fixture), two iterations (one step, then the measurement), no search.
TUNE_CONFIG = """
experiment = "fig4"
duration = 0.01
precision = "float64"
chunk = 2
seed = 3
n_train_worlds = 2
n_heldout_worlds = 2
compile = "fast"
solver = "newton1"
[move]
dp = [0.0, 0.0, -0.005]
t0 = 0.0
T = 0.01
[gains]
kp = 300.0
kv = 5.0
q_weights = [1.0, 2.0]
[uncertain]
object_mass_scale = {low = 0.8, high = 1.3}
wrench_std = {low = 0.0, high = 0.5}
[tune]
params = ["kp_trans", "kv_trans", "q_weights"]
iterations = 2
learning_rate = 0.3
[objective]
temperature = 0.05
[search]
methods = []
"""


def test_objimp_tune_improves_its_objective_through_mjx(problem, tmp_path, capsys):
    import json

    from objimp_jax import cli
    from objimp_jax.experiments import config as exp_config

    prob, _, _, r = problem
    cfg = tmp_path / "tune.toml"
    cfg.write_text(TUNE_CONFIG)
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    # The first iteration is the fixture's objective at the start gains, on the same worlds.
    objective_at_start = float(objective.robust(r["J"], prob.spec.robust, prob.spec.cvar_alpha))
    h = rep["gradient"]["history"]
    assert len(h) == 2 and h[0]["objective"] == pytest.approx(objective_at_start, rel=1e-9)
    # One step of the gradient through MJX lowers the objective (by 0.019 here, from 251.68:
    # kp = 300 misses the position bound by far, and one step of 0.3 in log space is small).
    assert h[0]["objective"] - h[1]["objective"] > 0.005
    assert rep["best_objective"] == h[1]["objective"] < rep["initial_objective"]
    assert rep["results"]["tuned"]["train"]["objective"] < rep["results"]["start"]["train"]["objective"]
    assert rep["solver"] == {"setting": "newton1", "iterations": 1, "ls_iterations": 1}
    assert rep["gradient"]["rollouts"] == 2 * 2 and not rep["methods"]  # no baseline asked for
    # The tuned gains are the start moved by one Adam step (±learning rate in log space,
    # against the sign of the objective's derivative: here K_p down, the objective's
    # internal-force term falling faster than its position term rises), written for
    # reproduce; the untuned rotational stiffness stays.
    g = exp_config.load_gains_file(out / "tuned_gains.toml")
    w = np.asarray(objective.robust_weights(r["J"], prob.spec.robust, prob.spec.cvar_alpha))
    jac = w @ np.asarray(r["jac"])  # the robust objective's derivatives in log space, at the start
    # (Adam's first step is the learning rate times g / (|g| + eps): measured 9e-6 short of it)
    assert g["kp"][0] == pytest.approx(300.0 * np.exp(-0.3 * np.sign(jac[0])), rel=1e-4)
    assert abs(np.log(g["kp"][0] / 300.0)) < 0.3
    assert list(g["kp"][3:]) == [300.0] * 3
    line = capsys.readouterr().out.strip()
    assert line.startswith("tune: objective ") and "-> " in line


def test_components_sum_to_the_objective_and_their_jacobians_to_its_gradient(problem):
    _, _, _, r = problem
    c, dc = np.asarray(r["components"]), np.asarray(r["components_jac"])
    assert c.shape == (2, 2) and dc.shape == (2, 2, 4)  # peak form: the soft peak and the effort term
    np.testing.assert_array_equal(c[:, :-1].sum(axis=1) + c[:, -1], r["J"])
    np.testing.assert_array_equal(dc[:, :-1].sum(axis=1) + dc[:, -1], r["jac"])


def test_levenberg_marquardt_model_predicts_the_closed_loop_for_a_small_step(problem):
    """The Gauss–Newton model of the robust objective, built from the forward-mode Jacobian of
    the components, predicts what a small step does to the objective through MJX (the same
    program evaluates the trial point): ρ = actual / predicted decrease near 1."""
    import jax.numpy as jnp

    from objimp_jax.tuning import lstsq

    prob, worlds, theta, r = problem
    w = objective.robust_weights(jnp.asarray(r["J"]), prob.spec.robust, prob.spec.cvar_alpha)
    res, a = lstsq.residuals(jnp.asarray(r["components"]), jnp.asarray(r["components_jac"]), w)
    f0 = float(w @ r["J"])
    np.testing.assert_allclose(float(jnp.sum(res**2)), f0, rtol=1e-12)
    delta, predicted, _ = lstsq.step(a, res, jnp.asarray(0.02))
    trial = prob.value_and_jacobian(np.asarray(theta) + np.asarray(delta), worlds)
    w1 = np.asarray(objective.robust_weights(jnp.asarray(trial["J"]), prob.spec.robust, prob.spec.cvar_alpha))
    actual = f0 - float(w1 @ trial["J"])
    assert float(predicted) > 0 and actual > 0
    assert actual / float(predicted) == pytest.approx(1.0, abs=0.2)


def test_objimp_tune_compare_runs_every_method_on_the_same_worlds_and_resumes(problem, tmp_path, capsys, monkeypatch):
    """``objimp tune --compare`` on this module's problem (its programs): every method on two
    seeds, traces of best objective against compute, the table, and a run cut short resumed
    from its parts file without running again what it had finished."""
    import json

    from objimp_jax import cli
    from objimp_jax.tuning import compare

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TUNE_CONFIG)
    out = tmp_path / "cmp"
    args = ["tune", str(cfg), "--compare", "--seeds", "2", "--trials", "4", "--batch", "2", "--out", str(out)]
    calls = []
    real = compare._method

    def failing(name, *a, **k):
        if name == "grid" and a[-2] == 1:  # seed 1's grid: the run stops there
            raise RuntimeError("cut short")
        calls.append(name)
        return real(name, *a, **k)

    monkeypatch.setattr(compare, "_method", failing)
    with pytest.raises(RuntimeError, match="cut short"):
        cli.main(args)
    assert not out.exists() and (tmp_path / "cmp.parts.jsonl").exists()
    assert calls == [*compare.METHODS, "adam", "lm", "random"]
    calls.clear()
    monkeypatch.setattr(compare, "_method", lambda name, *a, **k: calls.append(name) or real(name, *a, **k))
    assert cli.main(args) == 0
    assert calls == ["grid", "cmaes", "tpe", "optuna-cmaes"]  # seed 1's rest only
    assert not (tmp_path / "cmp.parts.jsonl").exists()
    doc = json.loads((out / "compare.json").read_text())
    p = doc["problems"]["tiny"]
    cost = p["tangent_cost"]["tangent_cost"]
    assert cost > 0
    for s in ("0", "1"):
        for m in compare.METHODS:
            t = p["seeds"][s][m]
            assert np.all(np.diff(t["best"]) <= 0) and np.all(np.diff(t["compute"]) > 0)
        assert p["seeds"][s]["tpe"]["compute"][-1] == 4 * 2  # 4 trials x 2 worlds
        assert p["seeds"][s]["lm"]["compute"][-1] == pytest.approx(2 * 2 * cost)  # 2 iterations x 2 worlds
        # The seeds' worlds differ, the methods of one seed share them: both gradient methods
        # start from the same gains on the same worlds.
        assert p["seeds"][s]["adam"]["best"][0] >= p["seeds"][s]["lm"]["best"][-1]
    assert p["seeds"]["0"]["adam"]["best"][0] != p["seeds"]["1"]["adam"]["best"][0]
    assert max(p["summary"]["tpe"]["fraction_of_tpe_compute_to_reach_tpe"]) <= 1.0
    assert (out / "compare.md").read_text().count("| tpe |") == 1
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert "reaches TPE's best" in capsys.readouterr().out


def test_objimp_tune_resumes_from_its_checkpoint_in_out(problem, tmp_path, monkeypatch):
    """A tune stopped in its final evaluation leaves ``--out/checkpoint`` (the gradient's
    state, the finished search, the evaluated chunks) and nothing else; the same command
    then resumes: no gradient iteration, search candidate or evaluated chunk runs again, the
    report is the uninterrupted run's, and the checkpoint is gone."""
    import json

    from objimp_jax import cli
    from objimp_jax.tuning import evaluate as ev

    cfg = tmp_path / "tune.toml"
    cfg.write_text(TUNE_CONFIG.replace("methods = []", 'methods = ["random"]\nsamples = 2'))
    real_eval, real_vj = ev.Problem.evaluate, ev.Problem.value_and_jacobian
    calls = {"evaluate": 0, "gradient": 0}

    def counting_eval(self, gains, worlds, stop_at=None):
        calls["evaluate"] += 1
        if stop_at is not None and calls["evaluate"] == stop_at:
            raise RuntimeError("stopped")
        return real_eval(self, gains, worlds)

    def counting_vj(self, theta, worlds):
        calls["gradient"] += 1
        return real_vj(self, theta, worlds)

    # The random search's 2 x 2 pairs are chunks 1-2 (of 2 pairs), the final evaluation's 4
    # gain sets x 5 worlds chunks 3-12: stop in the final evaluation's third chunk.
    monkeypatch.setattr(ev.Problem, "evaluate", lambda self, g, w: counting_eval(self, g, w, stop_at=5))
    monkeypatch.setattr(ev.Problem, "value_and_jacobian", counting_vj)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="stopped"):
        cli.main(["tune", str(cfg), "--out", str(out)])
    assert calls == {"evaluate": 5, "gradient": 2}
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint"]
    kept = sorted(p.name for p in (out / "checkpoint").iterdir())
    assert "gradient.npz" in kept and "search_random.npz" in kept
    assert sum(k.startswith("evaluation_") for k in kept) == 2
    calls.update(evaluate=0, gradient=0)
    monkeypatch.setattr(ev.Problem, "evaluate", lambda self, g, w: counting_eval(self, g, w))
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    assert calls == {"evaluate": 10 - 2, "gradient": 0} and not (out / "checkpoint").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["complete"] and len(rep["gradient"]["history"]) == 2
    assert rep["methods"]["random"]["n_candidates"] == 2
    # The uninterrupted run, in another folder, reports the same objectives and pass counts.
    assert cli.main(["tune", str(cfg), "--out", str(tmp_path / "whole")]) == 0
    whole = json.loads((tmp_path / "whole" / "report.json").read_text())
    for name in ("start", "tuned", "random_best", "paper"):
        for grp in ("train", "heldout", "nominal"):
            a, b = rep["results"][name][grp], whole["results"][name][grp]
            assert a["objective"] == b["objective"] and a["n_pass"] == b["n_pass"]
    objectives = [[h["objective"] for h in r["gradient"]["history"]] for r in (rep, whole)]
    assert objectives[0] == objectives[1]
