"""Tuning: the surrogate's maths, robust aggregates, the parameter space, the optimiser
loop on a stand-in problem, configs, gains files and the CLI's refusals (no MJX here)."""

from __future__ import annotations

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import cli, params
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import config as exp_config
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene
from objimp_jax.tuning import config, objective, search, space, tune


@pytest.fixture(scope="module")
def scene():
    return load_scene("dual_bar", coulomb_scale=0.0)


# ------------------------------------------------------------------ soft maximum


@pytest.mark.parametrize("seed", range(3))
def test_soft_max_bounds_the_peak_and_tends_to_it(seed):
    x = jnp.abs(jax.random.normal(jax.random.PRNGKey(seed), (200,), jnp.float64)) * 3
    peak = float(jnp.max(x))
    gaps = []
    for tau in (1.0, 0.1, 0.01, 0.001):
        s = float(objective.soft_max(x, tau))
        assert peak <= s <= peak + tau * np.log(x.size) + 1e-12
        gaps.append(s - peak)
    assert all(a >= b for a, b in itertools.pairwise(gaps))  # monotone in τ
    assert gaps[-1] < 1e-3


def test_soft_max_gradient_concentrates_on_the_worst_entry():
    x = jnp.array([0.2, 0.9, 0.5, 1.3, 1.25])
    g = jax.grad(objective.soft_max)(x, 0.01)
    assert np.isclose(float(jnp.sum(g)), 1.0)  # a soft arg-max
    assert int(jnp.argmax(g)) == 3 and float(g[3]) > 0.99


def test_robust_cvar_is_the_mean_of_the_worst_worlds():
    J = jnp.array([1.0, 5.0, 2.0, 4.0, 3.0, 0.5, 6.0, 2.5])
    assert np.isclose(float(objective.robust(J, "mean", 0.75)), float(jnp.mean(J)))
    assert np.isclose(float(objective.robust(J, "cvar", 0.75)), (6.0 + 5.0) / 2)  # worst 25 % of 8
    assert np.isclose(float(objective.robust(J, "cvar", 0.0)), float(jnp.mean(J)))
    assert np.isclose(float(objective.robust(J, "cvar", 0.99)), 6.0)  # at least one world
    w = objective.robust_weights(J, "cvar", 0.5)
    assert np.isclose(float(jnp.sum(w)), 1.0) and float(objective.robust(J, "cvar", 0.5)) >= float(jnp.mean(J))


def test_margin_shortfall_pays_each_bound_short_of_its_margin():
    mu, beta = 0.3, 0.01
    inside = jnp.array([0.2, 0.1, 0.5])  # every margin above 0.3 + many beta
    assert float(objective.margin_shortfall(inside, mu, beta)) < 1e-6
    short = jnp.array([0.9, 0.2, 1.4])  # margins 0.1, 0.8, -0.4: shortfalls 0.2, 0, 0.7
    assert np.isclose(float(objective.margin_shortfall(short, mu, beta)), 0.9, atol=3 * beta * np.log(2))
    g = jax.grad(objective.margin_shortfall)(short, mu, beta)
    np.testing.assert_allclose(np.asarray(g), [1.0, 0.0, 1.0], atol=1e-6)


def test_the_margin_form_keeps_a_met_bound_in_the_gradient_where_the_peak_form_drops_it():
    """Two bounds: one met with little margin (0.9), one worse (0.95): the soft maximum's
    gradient lies almost wholly on the worse one, the margin form's on both."""
    peaks = jnp.array([0.9, 0.95])
    g_peak = jax.grad(lambda p: objective.soft_max(p, 0.005))(peaks)
    g_margin = jax.grad(lambda p: objective.margin_shortfall(p, 0.3, 0.05))(peaks)
    assert float(g_peak[0]) < 1e-4 and float(g_peak[1]) > 0.999
    assert float(g_margin[0]) > 0.9 and float(g_margin[1]) > 0.9


# ------------------------------------------------------------------ parameter space


def test_space_maps_theta_to_gains_and_back(scene):
    g0 = params.make_gains(scene.nominal.grasps, kp=(100.0, 200.0), kv=2.0, int_kp=0.0, int_ki=0.5,
                           q_weights=(1.0, 3.0), dtype=jnp.float64)  # fmt: skip
    sp = space.make_space(["kp_trans", "kv", "int_kp", "int_ki", "q_weights"], scene.nominal.grasps)
    assert sp.size == 1 + 6 + 1 + 1 + 2 and len(sp.labels()) == sp.size
    th = sp.theta_of(g0)
    assert np.isclose(np.exp(th[0]), 100.0) and np.isclose(np.exp(th[-2:]), [1.0, 3.0]).all()
    assert np.isclose(np.exp(th[7]), space.LOG_FLOOR)  # a zero PI gain starts at the floor
    rng = np.random.default_rng(0)
    th2 = th + rng.normal(size=th.shape)
    g2 = sp.gains(jnp.asarray(th2), g0)
    np.testing.assert_allclose(sp.theta_of(g2), th2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(g2.kp[3:]), 200.0)  # untouched entries stay
    np.testing.assert_allclose(np.asarray(g2.int_limit), np.asarray(g0.int_limit))
    rebuilt = params.make_gains(scene.nominal.grasps, **space.gains_kwargs(g2), dtype=jnp.float64)
    for a, b in zip(jax.tree_util.tree_leaves(rebuilt), jax.tree_util.tree_leaves(g2), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


@pytest.mark.parametrize(
    ("names", "match"),
    [
        (["kp_tans"], "did you mean 'kp_trans'"),
        (["kp", "kp_rot"], "set the same gains"),
        (["kv_trans", "kv_trans"], "twice"),
        ([], "nothing to tune"),
    ],
)
def test_space_refuses_bad_names(scene, names, match):
    with pytest.raises(ObjimpError, match=match):
        space.make_space(names, scene.nominal.grasps)


def test_kp_trans_and_kp_rot_can_be_tuned_together(scene):
    sp = space.make_space(["kp_trans", "kp_rot"], scene.nominal.grasps)
    g = sp.gains(jnp.log(jnp.array([10.0, 20.0])), params.make_gains(scene.nominal.grasps, dtype=jnp.float64))
    np.testing.assert_allclose(np.asarray(g.kp), [10, 10, 10, 20, 20, 20])


# ------------------------------------------------------------------ the optimiser loop on a stand-in problem


class _Quadratic:
    """Stand-in with ``Problem``'s interface: per-world ``J_w = |theta − c_w|² + 1``."""

    def __init__(self, centres):
        self.c = np.asarray(centres, float)
        self.dtype = jnp.float64
        self.spec = objective.ObjectiveSpec(robust="cvar", cvar_alpha=0.5)
        self.rollouts = 0

    def value_and_jacobian(self, theta, worlds):
        del worlds
        th = np.asarray(theta)
        self.rollouts += len(self.c)
        J = np.sum((th - self.c) ** 2, axis=1) + 1.0
        return {"J": J, "jac": 2 * (th - self.c), "peak": J, "metrics": {"pass": J < 1.5}}


@pytest.mark.parametrize(("optimizer", "schedule"), [("adam", "constant"), ("sgd", "constant"), ("adam", "cosine")])
def test_gradient_descent_reduces_the_robust_objective(optimizer, schedule):
    prob = _Quadratic([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    res = search.gradient_descent(
        prob, np.array([3.0, -2.0]), None, optimizer, 60, 0.1, clip_norm=5.0, schedule=schedule
    )
    h = res["history"]
    assert h[1]["objective"] < h[0]["objective"]  # one step already helps
    # The minimiser of the worst-half mean of |θ − c|² over the square's corners is its centre.
    np.testing.assert_allclose(res["theta"], [0.5, 0.5], atol=0.1)
    assert h[-1]["rollouts"] == 60 * 4
    # The optimum is 0.5 + 1 on every corner; CVaR's subgradient steps oscillate near it.
    assert h[res["best_iteration"]]["objective"] < 1.5 + 0.1


def test_gradient_descent_uses_the_same_worlds_at_every_iteration():
    """Common random numbers: every iteration sees the very same worlds (draws and keys)."""

    class _Recording(_Quadratic):
        def __init__(self, centres):
            super().__init__(centres)
            self.seen = []

        def value_and_jacobian(self, theta, worlds):
            self.seen.append(worlds)
            return super().value_and_jacobian(theta, worlds)

    prob = _Recording([[0.0, 0.0], [1.0, 1.0]])
    worlds = (np.arange(2), {"keys": np.array([[0, 7], [0, 8]])})
    checked = []
    search.gradient_descent(prob, np.zeros(2), worlds, "adam", 4, 0.1,
                            on_iterate=lambda it, th: checked.append(it) or {"heldout_pass_rate": 0.5})  # fmt: skip
    assert len(prob.seen) == 4 and all(w is worlds for w in prob.seen)
    assert checked == [0, 1, 2, 3]


def test_gradient_descent_resumes_from_its_checkpoint(tmp_path):
    """Stopped after two iterations and resumed from the checkpoint, the run is the run that
    never stopped: the same iterates, history and optimiser state (Adam's moments)."""
    centres = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    args = (np.array([3.0, -2.0]), None, "adam", 5, 0.1)
    whole = search.gradient_descent(_Quadratic(centres), *args, clip_norm=5.0)

    class _Stop(Exception):
        pass

    def stop_at_2(it, theta):
        if it == 2:
            raise _Stop
        return {}

    ck = search.Checkpoint(tmp_path / "ck.npz", "config-a")
    with pytest.raises(_Stop):
        search.gradient_descent(_Quadratic(centres), *args, clip_norm=5.0, on_iterate=stop_at_2, checkpoint=ck)
    with np.load(ck.path) as z:
        assert int(z["next_iteration"]) == 2 and str(z["key"]) == "config-a"
    resumed = search.gradient_descent(_Quadratic(centres), *args, clip_norm=5.0, checkpoint=ck)
    assert resumed["complete"] and len(resumed["history"]) == 5
    for a, b in zip(whole["history"], resumed["history"], strict=True):
        assert a["theta"] == b["theta"] and a["objective"] == b["objective"] and a["rollouts"] == b["rollouts"]
    # A checkpoint of another config is not resumed from; a passed deadline starts nothing.
    other = search.gradient_descent(_Quadratic(centres), *args, clip_norm=5.0, deadline=0.0,
                                    checkpoint=search.Checkpoint(ck.path, "config-b"))  # fmt: skip
    assert not other["complete"] and other["history"] == []
    cut = search.gradient_descent(_Quadratic(centres), *args[:3], 7, 0.1, clip_norm=5.0, checkpoint=ck, deadline=0.0)
    assert not cut["complete"] and len(cut["history"]) == 5  # resumed, then stopped at the deadline


def test_montecarlo_world_keys_do_not_depend_on_the_batch():
    from objimp_jax.experiments import montecarlo

    a = [np.asarray(montecarlo.world_key(0, w)) for w in (3, 5)]
    b = [np.asarray(montecarlo.world_key(0, w)) for w in (5, 3)][::-1]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_cmaes_search_is_told_its_clipped_candidates_and_stays_in_the_box():
    class _Box:
        spec = objective.ObjectiveSpec(robust="mean")
        rollouts = 0

    calls = []

    def fake_search(problem, thetas, worlds, n_worlds, chunk, progress=None):
        calls.append(np.asarray(thetas))
        obj = np.sum((np.asarray(thetas) - np.log([20.0, 3.0])) ** 2, axis=1)
        return {"objectives": obj, "n_pass": np.zeros(len(obj), int), "rollouts": len(obj) * n_worlds}

    lows, highs = np.array([1.0, 1.0]), np.array([100.0, 10.0])
    orig = search.search
    try:
        search.search = fake_search
        r = search.cmaes_search(_Box(), np.log([1.0, 1.0]), lows, highs, None, 2, 4, 30, popsize=6, seed=0)
    finally:
        search.search = orig
    allx = np.concatenate(calls)
    assert np.all(allx >= np.log(lows) - 1e-12) and np.all(allx <= np.log(highs) + 1e-12)
    assert r["rollouts"] == 30 * 6 * 2 and len(r["objectives"]) == 180
    np.testing.assert_allclose(np.exp(r["theta"]), [20.0, 3.0], rtol=1e-2)
    t = search.best_so_far(r["objectives"], 2)
    assert t["rollouts"][-1] == 360 and np.all(np.diff(t["best_objective"]) <= 0)


def test_grid_and_random_candidates_cover_the_box():
    g = search.grid_thetas(np.zeros(2), np.array([1.0, 10.0]), np.array([100.0, 1000.0]), 3)
    assert g.shape == (9, 2)
    np.testing.assert_allclose(np.exp(np.unique(g[:, 0])), [1, 10, 100])
    r = search.random_thetas(np.array([1.0, 10.0]), np.array([100.0, 1000.0]), 50, seed=3)
    assert r.shape == (50, 2) and np.all(np.exp(r) >= [1, 10]) and np.all(np.exp(r) <= [100, 1000])


# ------------------------------------------------------------------ configs, gains files, CLI

GOOD = """
experiment = "fig4"
duration = 0.05
precision = "float64"
n_train_worlds = 2
n_heldout_worlds = 2
[gains]
kp = 100.0
[tune]
params = ["kp_trans", "kv_trans"]
iterations = 2
[search]
methods = ["grid"]
points = 2
[search.ranges]
kp_trans = [50.0, 5000.0]
"""


def test_a_good_config_parses():
    cfg = config.parse_tune(__import__("tomllib").loads(GOOD))
    assert cfg.params == ("kp_trans", "kv_trans") and cfg.n_train == 2 and cfg.mc.n_worlds == 4
    assert cfg.ranges == {"kp_trans": (50.0, 5000.0)} and cfg.objective.kind == "free"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (("[tune]", "[tuen]"), "did you mean 'tune'"),
        (('params = ["kp_trans", "kv_trans"]', 'params = ["kp_trans", "kvv"]'), "did you mean 'kv'"),
        (("iterations = 2", "iterations = 2\nlearning_rate = -1.0"), "learning_rate: must be positive"),
        (("iterations = 2", "iterations = 2\noptimiser = 'adam'"), "did you mean 'optimizer'"),
        (("iterations = 2", "iterations = 2\nschedule = 'linear'"), "expected one of constant, cosine"),
        (("points = 2", "points = 100"), "over 4096"),
        (("kp_trans = [50.0, 5000.0]", "kp_trans = [5000.0, 50.0]"), "must be below"),
        (("kp_trans = [50.0, 5000.0]", "kv_rot = [1.0, 2.0]"), "unknown key 'kv_rot'"),
        (("kp = 100.0", "kp = -100.0"), "kp: must be positive"),
        (("n_train_worlds = 2", "n_train_worlds = 0"), "n_train_worlds: must be at least 1"),
        (('experiment = "fig4"', 'experiment = "fig9"'), "unknown experiment"),
        (("[search]", "[objective]\ncvar_alpha = 1.0\n[search]"), "cvar_alpha: must be below 1"),
        (('experiment = "fig4"', 'experiment = "fig5"\nsolver = "speed"'), "unknown solver setting 'speed'"),
        (('methods = ["grid"]', 'method = "grid"'), "did you mean 'methods'"),
        (('methods = ["grid"]', 'methods = ["grid", "bayes"]'), "expected one of grid, random, cmaes"),
        (('methods = ["grid"]', 'methods = ["grid", "grid"]'), "lists a method twice"),
        (('methods = ["grid"]', 'methods = "grid"'), "expected a list"),
        (("[search]", "[objective]\nform = 'softmax'\n[search]"), "expected one of peak, margin"),
        (("[search]", "[objective]\ntarget_margin = 1.0\n[search]"), "target_margin: must be below 1"),
        (("iterations = 2", "iterations = 2\nheldout_every = -1"), "heldout_every: must be at least 0"),
        (('methods = ["grid"]', 'methods = ["cmaes"]\npopsize = 1'), "popsize: must be at least 2"),
    ],
)
def test_config_errors_are_one_line(edit, match):
    import tomllib

    with pytest.raises(ObjimpError, match=match) as e:
        config.parse_tune(tomllib.loads(GOOD.replace(*edit)))
    assert "\n" not in str(e.value)


def test_tuned_gains_toml_round_trips_into_make_gains(tmp_path, scene):
    exp = paper.get("fig4")
    g = params.make_gains(scene.nominal.grasps, kp=(1234.5, 1600.0), kv=(17.25, 20.0), int_kp=0.31, int_ki=0.77,
                          q_weights=(1.0, 1.5), ideal_inertia=(1.0, 2.0, 3.0), dtype=jnp.float64)  # fmt: skip
    kw = {**exp.gains, **space.gains_kwargs(g, ("kp", "kv", "int_kp", "int_ki", "q_weights", "ideal_inertia"))}
    path = tmp_path / "tuned_gains.toml"
    path.write_text(tune.gains_toml(kw, "fig4"))
    loaded = exp_config.load_gains_file(path)
    back = paper.make_gains(exp, scene, dtype=jnp.float64, **loaded)
    for f in ("kp", "kv", "int_kp", "int_ki", "q_weights", "ideal_inertia", "ideal_mass"):
        np.testing.assert_allclose(np.asarray(getattr(back, f)), np.asarray(getattr(g, f)), rtol=1e-15)


def test_every_gain_a_tune_writes_is_read_back(tmp_path, scene):
    """``tuned_gains.toml`` with every field ``gains_kwargs`` writes (the posture gains
    included) is a gains file ``--gains`` accepts, and rebuilds the same gains."""
    g = params.make_gains(scene.nominal.grasps, posture_kp=7.5, posture_kv=3.25, fext_filter_tau=0.01,
                          dls_lambda=0.04, dtype=jnp.float64)  # fmt: skip
    path = tmp_path / "tuned_gains.toml"
    path.write_text(tune.gains_toml(space.gains_kwargs(g), "fig4"))
    back = params.make_gains(scene.nominal.grasps, dtype=jnp.float64, **exp_config.load_gains_file(path))
    for f, v in space.gains_kwargs(g).items():
        np.testing.assert_allclose(np.asarray(getattr(back, f)), np.asarray(v), rtol=1e-15, err_msg=f)


def test_gains_file_errors(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text("[gains]\nkpp = 3.0\n")
    with pytest.raises(ObjimpError, match="did you mean 'kp'"):
        exp_config.load_gains_file(p)
    p.write_text("[gain]\nkp = 3.0\n")
    with pytest.raises(ObjimpError, match="did you mean 'gains'"):
        exp_config.load_gains_file(p)
    p.write_text("[gains]\nkp = 'stiff'\n")
    with pytest.raises(ObjimpError, match="expected a number"):
        exp_config.load_gains_file(p)


def test_cli_tune_refuses_a_bad_config_and_leaves_out_untouched(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(GOOD.replace("iterations = 2", "iterations = 0"))
    out = tmp_path / "out"
    assert cli.main(["tune", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "iterations: must be at least 1" in err[0]
    assert not out.exists()


def test_cli_reproduce_refuses_bad_gains_before_running(tmp_path, capsys):
    g = tmp_path / "g.toml"
    g.write_text("[gains]\nkv = 0.0\n")
    out = tmp_path / "out"
    assert cli.main(["reproduce", "fig4", "--gains", str(g), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kv: must be positive" in err[0]
    assert not out.exists()


# ------------------------------------------------------------------ the pipeline on a cheap stand-in


class _StandIn(__import__("tuning.evaluate", fromlist=["Problem"]).Problem):
    """``Problem`` with the rollout replaced by an analytic world: ``J`` is the squared
    log-distance of ``kp_trans`` and ``kv_trans`` from (1500, 20) plus the world's mass
    misfit; everything else (space, worlds, search, reports, files) is the real code."""

    def __init__(self, exp, dtype, sp, spec, base_gains, compiler_options=None, latency=False, timing=None):
        from objimp_jax.experiments import batched

        self.exp, self.dtype, self.space, self.spec, self.base = exp, dtype, sp, spec, base_gains
        self.latency = latency
        self.runner = batched.Runner(exp, dtype, timing, latency=latency)
        self.mx = self.runner.mx
        self.n_windows = 5
        self.time_series_t = np.arange(5) * 1e-3
        self.compile_s, self.rollouts, self._exe = 0.0, 0, {}

    @staticmethod
    def _J(g, scale):
        return (jnp.log(g.kp[0] / 1500.0) ** 2 + jnp.log(g.kv[0] / 20.0) ** 2) * 4 + 0.1 * (scale - 1.0) ** 2

    def _out(self, J):
        B = J.shape[0]
        m = {"pos_err_max_m": J * 1e-3, "pass_pos_err": J < 1, "pass": J < 1, "diverged": np.zeros(B, bool)}
        series = {"pos_err_m": np.outer(J, np.ones(5)) * 1e-3, "int_force_N": np.outer(J, np.ones(5))}
        return {"J": J, "peak": J, "soft_peak": J, "effort": 0 * J, "metrics": m, "series": series}

    def evaluate(self, gains, worlds):
        scale = np.asarray(worlds.plants.object_mass_scale)
        self.rollouts += len(scale)
        return self._out(np.asarray(jax.vmap(self._J)(gains, jnp.asarray(scale))))

    def value_and_jacobian(self, theta, worlds):
        scale = jnp.asarray(np.asarray(worlds.plants.object_mass_scale))
        self.rollouts += len(scale)
        if not hasattr(self, "_vj"):
            f = lambda th, sc: jax.vmap(lambda s: self._J(self.space.gains(th, self.base), s))(sc)  # noqa: E731
            self._vj = jax.jit(lambda th, sc: (f(th, sc), jax.jacfwd(f)(th, sc)))
        J, jac = self._vj(jnp.asarray(theta), scale)
        return {**self._out(np.asarray(J)), "jac": np.asarray(jac)}


@pytest.mark.slow
def test_tune_pipeline_writes_its_outputs_and_tunes(tmp_path, monkeypatch):
    import tomllib

    from objimp_jax.tuning import evaluate

    monkeypatch.setattr(evaluate, "Problem", _StandIn)
    raw = tomllib.loads(
        GOOD.replace("iterations = 2", "iterations = 25\nlearning_rate = 0.25\nheldout_every = 5")
        .replace("points = 2", "points = 4\nsamples = 10\npopsize = 4\ngenerations = 3")
        .replace('methods = ["grid"]', 'methods = ["grid", "random", "cmaes"]')
        + "[uncertain]\nobject_mass_scale = {low = 0.8, high = 1.2}\ncontrol_delay = {low = 0, high = 2}\n"
    )
    cfg = config.parse_tune(raw)
    out = tmp_path / "out"
    doc = tune.run_tune(cfg, out, log=lambda m: None)
    assert sorted(p.name for p in out.iterdir()) == ["methods.png", "objective.png", "report.json", "report.md",
                                                      "trajectories.png", "tuned_gains.toml"]  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    assert rep["final_objective"] < 0.1 * rep["initial_objective"]
    assert len(rep["gradient"]["history"]) == 25 and rep["gradient"]["rollouts"] == 25 * 2
    checked = [h["iteration"] for h in rep["gradient"]["history"] if "heldout_pass_rate" in h]
    assert checked == [0, 5, 10, 15, 20, 24]  # every 5th iterate and the last; their rollouts are not the tuner's
    m = rep["methods"]
    assert m["grid"]["n_candidates"] == 16 and m["grid"]["rollouts"] == 16 * 2
    assert m["random"]["rollouts"] == 10 * 2 and m["cmaes"]["rollouts"] == 3 * 4 * 2
    assert rep["heldout_pass_rate"] == 1.0 and rep["heldout_pass_rate_ci"][1] == 1.0
    assert set(rep["results"]) == {"start", "tuned", "grid_best", "random_best", "cmaes_best", "paper"}
    held = rep["results"]["tuned"]["heldout"]
    assert held["n_worlds"] == 2 and held["per_bound"]["pos_err"]["n_pass"] == 2
    assert held["feasible"]["n_worlds"] == 2 and held["infeasible"]["n_worlds"] == 0
    assert rep["feasibility"]["rule"] is None and rep["feasibility"]["oracle"] is None  # fig4 has none
    assert rep["crn_check"]["abs_diff"] < 1e-9
    g = exp_config.load_gains_file(out / "tuned_gains.toml")
    assert np.isclose(g["kp"][0], 1500.0, rtol=0.05) and np.isclose(g["kv"][0], 20.0, rtol=0.05)
    assert list(g["kp"][3:]) == [100.0] * 3  # untuned entries keep the config's start
    assert doc["best_objective"] <= m["grid"]["best_objective"] + 1e-9
    md = (out / "report.md").read_text()
    assert "| `kp_trans` |" in md and "Wilson" in md and "CMA-ES" in md and "(gradient)" in md
    c = rep["comparison"]["methods"]["grid"]
    assert c["gradient_within"] and c["gradient_rollouts_to_within"] <= 25 * 2
    # The report renders again from report.json, and runs compare on one figure.
    from objimp_jax.tuning import report

    assert report.main([str(tmp_path / "again"), str(out / "report.json"), "--render"]) == 0
    assert (tmp_path / "again" / "report.md").read_text() == md
    assert report.main([str(tmp_path / "both.png"), f"{out / 'report.json'}=a", f"{out / 'report.json'}=b"]) == 0
    assert (tmp_path / "both.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_tune_reports_the_worlds_no_controller_can_pass_apart_with_their_oracle(tmp_path, monkeypatch):
    """A contact task whose wrist sensors are biased by up to 1 N: the worlds whose biases
    add up past the contact-force tolerance are counted apart on the training and held-out
    worlds, and the held-out ones run again without their biases (the oracle)."""
    import tomllib

    from objimp_jax.tuning import evaluate

    monkeypatch.setattr(evaluate, "Problem", _StandIn)
    raw = tomllib.loads(
        GOOD.replace('experiment = "fig4"', 'experiment = "fig5"')
        .replace("n_heldout_worlds = 2", "n_heldout_worlds = 12")
        .replace('methods = ["grid"]', "methods = []")
        + "[uncertain]\nwrench_bias = {low = -1.0, high = 1.0}\n"
    )
    out = tmp_path / "out"
    doc = tune.run_tune(config.parse_tune(raw), out, log=lambda m: None)
    f = doc["feasibility"]
    assert "0.5 N" in f["rule"] and len(f["offset_N"]) == 14
    inf = np.abs(np.asarray(f["offset_N"])) >= 0.5
    assert f["infeasible_heldout"] == (2 + np.flatnonzero(inf[2:])).tolist() and len(f["infeasible_heldout"]) > 0
    held = doc["results"]["tuned"]["heldout"]
    assert held["infeasible"]["n_worlds"] == len(f["infeasible_heldout"])
    assert held["feasible"]["n_worlds"] + held["infeasible"]["n_worlds"] == 12
    assert len(f["oracle"]["tuned"]["pass"]) == len(f["oracle"]["worlds"]) == len(f["infeasible_heldout"])
    md = (out / "report.md").read_text()
    assert "Oracle" in md and "infeasible worlds" in md
