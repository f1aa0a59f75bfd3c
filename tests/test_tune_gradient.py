"""The forward-mode gradient of the tuning objective through the MJX closed loop, against
central finite differences of the same objective (float64, a very short horizon), then real
``objimp tune`` runs of the same problem improving its objective through MJX.

The problem is the tune part of ``objimp bench --evidence --rehearsal``: the GPU config
``tune_fig4_gpu.toml`` (six gains, the lab's uncertainty model with its actuation delay and
jitter, the object board's lag, the margin objective, one Newton step) on 10 ms and two
worlds. Its programs are the rehearsal's, compiled once for both: this module and
``test_bench.py`` share an ``xdist_group``, so that one worker runs them one after the other
and the second reads the first's programs from the session's program cache.
"""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from objimp_jax import runtime
from objimp_jax.bench import evidence
from objimp_jax.tuning import config as tune_config
from objimp_jax.tuning import objective, tune

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("tune_programs")]

RAW = evidence.raw_config("tune", rehearsal=True)
CFG = tune_config.parse_tune(copy.deepcopy(RAW), "the rehearsal's tune config")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return repr(v)


def toml_text(raw: dict) -> str:
    """``raw`` (a parsed config) as TOML: top-level tables as tables, deeper ones inline."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in raw.items() if not isinstance(v, dict)]
    for k, v in raw.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())]
    return "\n".join(lines) + "\n"


TUNE_CONFIG = toml_text(RAW)


def test_the_config_text_is_the_rehearsals_config():
    assert tune_config.parse_tune(tomllib.loads(TUNE_CONFIG), "text") == CFG


@pytest.fixture(scope="module")
def problem():
    with runtime.precision("float64") as dtype:
        su = tune.setup(CFG, dtype)
        prob = su.problem
        assert prob.exp.solver == "newton1" and prob.latency and prob.timing.object_lag == 1
        worlds = su.batch(range(CFG.n_train), CFG.mc)  # the tune's training worlds
        yield prob, worlds, su.theta0, prob.value_and_jacobian(su.theta0, worlds)


def test_forward_gradient_matches_central_differences(problem):
    """The forward-mode Jacobian against central differences of the objective, every
    perturbed gain set on every world in one batch of the tune's evaluation program (the
    objective alone, no tangents: the search's and held-out check's program)."""
    import jax
    import jax.numpy as jnp

    from objimp_jax.tuning import evaluate

    prob, worlds, theta, r = problem
    n_p, n_w = len(theta), worlds.n
    with runtime.precision("float64"):
        h = 1e-4
        thetas = [theta + s * h * np.eye(n_p)[j] for j in range(n_p) for s in (1.0, -1.0)]
        gains = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[prob.gains_of(t) for t in thetas for _ in range(n_w)])
        pairs = evaluate.take(worlds, np.tile(np.arange(n_w), len(thetas)))
        chunk = CFG.mc.common.chunk  # the rehearsal's 4 pairs: the shape its searches compiled
        J = np.asarray(evaluate.evaluate_pairs(prob, gains, pairs, chunk)["J"]).reshape(n_p, 2, n_w)
        fd = (J[:, 0] - J[:, 1]).T / (2 * h)
    assert np.all(np.isfinite(r["jac"])) and np.abs(fd).max() > 1e-2  # the objective does depend on the gains
    # Every entry within 2e-5 of the world's largest partial derivative (measured: 7.4e-6 and
    # 4.5e-6 on the two worlds, the same with the differences taken through the gradient's
    # program or the evaluation's; they carry truncation and solver residue).
    tol = 2e-5 * np.abs(fd).max(axis=1, keepdims=True)
    assert np.all(np.abs(r["jac"] - fd) <= tol)
    # The two worlds differ (object mass, noise), and so do their gradients.
    assert not np.allclose(r["jac"][0], r["jac"][1], rtol=1e-3)


def test_soft_peaks_bound_the_true_peak_and_the_components_are_margin_shortfalls(problem):
    prob, _, _, r = problem
    n_terms = prob.n_windows * (3 + 2 * 6)  # position (3), internal force and moment (2 arms x 6)
    tau = prob.spec.temperature
    assert np.all(r["soft_peak"] >= r["peak"] - 1e-12)
    assert np.all(r["soft_peak"] <= r["peak"] + tau * np.log(n_terms) + 1e-12)
    # The true metrics ride along: the normalised peak is the worst bounded quantity.
    m = r["metrics"]
    worst = np.maximum(
        np.max(m["pos_err_max_m"], -1) / 1e-3,
        np.maximum(np.max(m["int_force_max_N"], -1), np.max(m["int_moment_max_Nm"], -1)),
    )
    np.testing.assert_allclose(r["peak"], worst, rtol=1e-5)
    # Each bound's component is β softplus((peak_b - (1 - μ)) / β) of its soft peak.
    beta, mu = prob.spec.softness, prob.spec.target_margin
    want = beta * np.logaddexp(0.0, (np.asarray(r["bound_peaks"]) - (1.0 - mu)) / beta)
    np.testing.assert_allclose(r["components"][:, :-1], want, rtol=1e-12, atol=1e-300)
    assert np.all(r["J"] > 0.01)  # margins are short on both worlds: the gradient has work to do


def test_objimp_tune_improves_its_objective_through_mjx(problem, tmp_path, capsys):
    import json

    from objimp_jax import cli
    from objimp_jax.experiments import config as exp_config

    prob, _, theta0, r = problem
    cfg = tmp_path / "tune.toml"
    cfg.write_text(TUNE_CONFIG)
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    # The first iteration is the fixture's objective at the start gains, on the same worlds.
    objective_at_start = float(objective.robust(r["J"], prob.spec.robust, prob.spec.cvar_alpha))
    h = rep["gradient"]["history"]
    assert len(h) == CFG.iterations and h[0]["objective"] == pytest.approx(objective_at_start, rel=1e-9)
    # Adam's first step, in log-gain space: the learning rate times -g / (|g| + 1e-8) for the
    # robust objective's gradient g, clipped to norm 1: about the learning rate against the
    # sign of each derivative (kp_rot's, 7e-6 here, falls 0.1 % short of it).
    w = np.asarray(objective.robust_weights(r["J"], prob.spec.robust, prob.spec.cvar_alpha))
    g = w @ np.asarray(r["jac"])
    g = g * min(1.0, CFG.clip_norm / np.linalg.norm(g))
    step = np.asarray(h[1]["theta"]) - np.asarray(theta0)
    np.testing.assert_allclose(step, -CFG.learning_rate * g / (np.abs(g) + 1e-8), rtol=1e-9)
    # Three steps lower the objective (measured 1.418 -> 1.297 on these worlds); the best
    # iterate is what the report and tuned_gains.toml carry.
    objectives = [x["objective"] for x in h]
    assert rep["best_objective"] == min(objectives) < objectives[0] - 0.01
    assert rep["results"]["tuned"]["train"]["objective"] < rep["results"]["start"]["train"]["objective"]
    assert rep["solver"] == {"setting": "newton1", "iterations": 1, "ls_iterations": 1}
    assert rep["gradient"]["rollouts"] == CFG.iterations * CFG.n_train and set(rep["methods"]) == {"random"}
    # The start is the paper's gains: that set runs once and both rows read its results. The
    # rollouts: the gradient's, the random search's, and three gain sets (start, tuned,
    # random's best) on every training, held-out and nominal world.
    assert rep["evaluated_as"] == {"paper": "start"}
    assert rep["results"]["paper"]["heldout"] == rep["results"]["start"]["heldout"]
    n_eval = 3 * (CFG.n_train + CFG.n_heldout + 1)
    n_checks = len({*range(0, CFG.iterations, CFG.heldout_every), CFG.iterations - 1}) * CFG.n_heldout
    n_oracle = 2 * len((rep.get("oracle") or {}).get("worlds", []))
    searched = rep["gradient"]["rollouts"] + rep["methods"]["random"]["rollouts"]
    assert rep["rollouts_total"] == searched + n_checks + n_eval + n_oracle
    best = np.asarray(h[int(np.argmin(objectives))]["theta"])
    tuned = exp_config.load_gains_file(out / "tuned_gains.toml")
    np.testing.assert_allclose(np.log(tuned["kp"][0]), best[0], rtol=1e-9)  # kp_trans, in log space
    line = capsys.readouterr().out.strip()
    assert line.startswith("tune: objective ") and "-> " in line


def test_components_sum_to_the_objective_and_their_jacobians_to_its_gradient(problem):
    prob, _, _, r = problem
    c, dc = np.asarray(r["components"]), np.asarray(r["components_jac"])
    k = objective.n_components(prob.spec)  # margin form: one shortfall per bound, then the effort term
    assert c.shape == (2, k) and dc.shape == (2, k, 6) and k > 2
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
    args = ["tune", str(cfg), "--compare", "--seeds", "2", "--trials", "4", "--batch", "4", "--out", str(out)]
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
        # 4 trials x 2 worlds; the grid's 2^6 points are cut to the trials as well
        assert p["seeds"][s]["tpe"]["compute"][-1] == p["seeds"][s]["grid"]["compute"][-1] == 4 * 2
        assert p["seeds"][s]["lm"]["compute"][-1] == pytest.approx(CFG.iterations * CFG.n_train * cost)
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
    cfg.write_text(TUNE_CONFIG)  # the random search's 2 candidates beside the gradient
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

    # Chunks of 4 (gains, world) pairs: the held-out checks of iterations 0 and 2 (2 worlds
    # each) are chunks 1-2, the random search's 2 x 2 pairs chunk 3, the final evaluation's
    # 3 gain sets (the start is the paper's, run once) x 5 worlds chunks 4-7: stop in the
    # final evaluation's third chunk.
    monkeypatch.setattr(ev.Problem, "evaluate", lambda self, g, w: counting_eval(self, g, w, stop_at=6))
    monkeypatch.setattr(ev.Problem, "value_and_jacobian", counting_vj)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="stopped"):
        cli.main(["tune", str(cfg), "--out", str(out)])
    assert calls == {"evaluate": 6, "gradient": CFG.iterations}
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint"]
    kept = sorted(p.name for p in (out / "checkpoint").iterdir())
    assert "gradient.npz" in kept and "search_random.npz" in kept
    assert sum(k.startswith("evaluation_") for k in kept) == 2
    calls.update(evaluate=0, gradient=0)
    monkeypatch.setattr(ev.Problem, "evaluate", lambda self, g, w: counting_eval(self, g, w))
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 0
    assert calls == {"evaluate": 4 - 2, "gradient": 0} and not (out / "checkpoint").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["complete"] and len(rep["gradient"]["history"]) == CFG.iterations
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


def test_objimp_tune_gradient_check_holds_the_tangent_against_central_differences(problem, tmp_path, capsys):
    """``objimp tune --gradient-check`` on the same problem: its tangent is the fixture's
    gradient (the same program and worlds); on this smooth 10 ms loop the central differences
    converge on it (measured: at most 1.5e-3 of it at h = 0.1, 3.4e-5 at 0.001, where a
    derivative below 1 % of |g| is compared with 1 % of |g|), and the objective falls along
    −g/|g| as predicted to first order at the smallest step (measured 1e-5 of 2.6e-3)."""
    import json

    from objimp_jax import cli
    from objimp_jax.tuning import gradcheck

    prob, _, _, r = problem
    cfg = tmp_path / "tune.toml"
    cfg.write_text(TUNE_CONFIG)
    out = tmp_path / "check"
    assert cli.main(["tune", str(cfg), "--gradient-check", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "6 of 6 derivatives agree" in printed and "falls along" in printed
    doc = json.loads((out / "gradient_check.json").read_text())
    assert "# Gradient check: fig4" in (out / "gradient_check.md").read_text()
    w = np.asarray(objective.robust_weights(r["J"], prob.spec.robust, prob.spec.cvar_alpha))
    g = w @ np.asarray(r["jac"])
    params = doc["params"]
    assert list(params) == list(prob.space.labels())
    np.testing.assert_allclose([p["tangent"] for p in params.values()], g, rtol=1e-12)
    for label, p in params.items():
        rel = p["relative_difference"]
        assert rel["0.1"] < 5e-3 and rel["0.01"] < 2e-4 and rel["0.001"] < 2e-4, (label, rel)
        assert p["agrees_at"] == ["0.1", "0.01", "0.001"]
    first = doc["line"][0]
    assert doc["descends"] == list(gradcheck.LINE)
    assert abs(first["objective"] - first["predicted"]) < 0.02 * abs(first["change"])
    assert doc["rollouts"] == CFG.n_train * (1 + len(gradcheck.STEPS) * 2 * len(params) + len(gradcheck.LINE))
    # Refusals, in one line and before anything runs.
    assert cli.main(["tune", str(cfg), "--gradient-check", "--compare", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--gradient-check" in err and not (tmp_path / "x").exists()
    (tmp_path / "file").write_text("x")
    assert cli.main(["tune", str(cfg), "--gradient-check", "--out", str(tmp_path / "file")]) == 2
    assert "is a file" in capsys.readouterr().err
