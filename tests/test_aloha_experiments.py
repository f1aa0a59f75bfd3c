"""The ALOHA experiments (aloha-descent, aloha-press; experiments/paper.py): their bounds
are stated and reach every job, their moves fit the arms' placement and the scale, and
short closed loops of both, with the experiments' own gains, pass on the C engine (the
solver settings are held to the committed check with every experiment's,
tests/test_solvers.py).

The closed loops run on the MuJoCo C engine: an MJX compile of the MJCF arm models takes
minutes on a CPU, and the C engine runs the same jitted controller."""

from __future__ import annotations

import dataclasses
import pathlib

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import shared

from objimp_jax import api, metrics
from objimp_jax.experiments import config, paper, reproduce
from objimp_jax.plant import load_scene
from objimp_jax.scenes import build_aloha

ROOT = pathlib.Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py


def test_the_experiments_state_their_bounds():
    d, p = paper.get("aloha-descent"), paper.get("aloha-press")
    assert (d.scene, d.kind, p.scene, p.kind) == ("aloha_bar", "free", "aloha_scale", "contact")
    assert d.bounds == metrics.PAPER_BOUNDS  # the paper's 1 mm, 1 N, 1 N m
    assert p.bounds == dataclasses.replace(metrics.PAPER_BOUNDS, force_cmd=5.0, force_tol=0.25)
    assert p.move["force"] == 5.0 <= 10.0
    text = reproduce.bounds_text(p.kind, p.bounds)
    assert text["contact_force_err_max_N"] == "|F - 5.0| < 0.25 N from 1.0 s after first contact"
    assert reproduce.bounds_text(d.kind, d.bounds) == reproduce.BOUNDS["free"]


def test_every_contact_experiment_judges_the_force_it_commands():
    for e in paper.EXPERIMENTS.values():
        if e.kind == "contact":
            assert e.bounds.force_cmd == e.move["force"], e.name


def test_a_changed_force_is_the_force_judged():
    """A config's or the API's ``force`` moves the bound's command with it (the tolerance kept)."""
    sweep = config.parse_sweep({"experiment": "aloha-press", "move": {"force": 3.0}, "axes": {"kv": [18.0]}})
    exp = config.experiment_of(sweep.common)
    assert (exp.bounds.force_cmd, exp.bounds.force_tol) == (3.0, 0.25)
    assert api.experiment("fig5", move={"force": 8.0}).bounds.force_cmd == 8.0
    assert api.experiment("aloha-press", duration=1.0).bounds == paper.get("aloha-press").bounds


def test_the_moves_fit_the_placement_and_reach_the_scale():
    """The descent is the one the arms were placed for; the press goes 2 cm past the pad's
    top (0.05 m below the bar at home) and so stays within that descent."""
    d, p = paper.get("aloha-descent"), paper.get("aloha-press")
    assert abs(d.move["dp"][2]) == build_aloha.DESCENT
    scene = load_scene(p.scene)
    m, data = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_resetDataKeyframe(m, data, m.key("home").id)
    mujoco.mj_forward(m, data)
    pad = m.geom("scale_pad_geom").id
    pad_top = data.geom_xpos[pad][2] + m.geom_size[pad][2]
    bar_bottom = data.xpos[scene.obj_body][2] - paper._object_bottom(scene)
    np.testing.assert_allclose(bar_bottom - pad_top, build_aloha.SCALE_GAP, atol=1e-9)
    overshoot = abs(p.move["dp"][2]) - build_aloha.SCALE_GAP
    assert 0.0 < overshoot <= 0.02 + 1e-12 and abs(p.move["dp"][2]) <= build_aloha.DESCENT


def test_the_grasp_line_on_aloha_is_world_x():
    scene = load_scene("aloha_bar")
    m, data = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_resetDataKeyframe(m, data, m.key("home").id)
    mujoco.mj_forward(m, data)
    p = np.stack([data.site_xpos[m.site(f"grasp_{side}").id] for side in ("left", "right")])
    axes = np.asarray(metrics.grasp_line_axes(jnp.asarray(p), jnp.asarray(data.xpos[scene.obj_body])))
    np.testing.assert_allclose(np.abs(axes), [[1.0, 0.0, 0.0]] * 2, atol=1e-9)


# ------------------------------------------------------------------ closed loops (C engine)
# The short runs of tests/shared.py, which the golden cases compare too (one run each).


@pytest.mark.slow
@pytest.mark.xdist_group("aloha_bar")
def test_a_short_descent_passes_on_the_c_engine():
    """1.5 cm in 0.15 s from t = 0.05 s (0.25 s in all): the bounds hold, inside (measured
    with the experiment's gains: position error 0.26 of its bound, internal force along
    the grasp line 0.05 of its bound)."""
    r = shared.run("aloha-descent", "c")
    out, m, exp = r["rollout"], r["metrics"], shared.experiment("aloha-descent")
    assert bool(m["pass"]) and not bool(out.diverged) and not bool(out.saturated)
    assert float(np.max(m["pos_err_max_m"])) < 0.5 * exp.bounds.pos_err
    assert float(m["int_force_grasp_line_max_N"]) < 0.1 * exp.bounds.int_force


@pytest.mark.slow
@pytest.mark.xdist_group("aloha_scale")
def test_a_short_press_detects_the_scale_and_presses():
    """6 cm down in 0.5 s from t = 0.05 s: the bar touches the pad at about 0.4 s, the
    contact is detected, and the 5 N built up over 0.2 s is on the scale from 0.8 s on
    (measured: within 0.023 N, the internal force within 0.098 N)."""
    r = shared.run("aloha-press", "c")
    out, m = r["rollout"], r["metrics"]
    rec = out.records
    assert not bool(out.diverged) and bool(np.asarray(rec.in_contact)[-1])
    assert 0.35 < float(m["t_first_contact_s"]) < 0.45
    last = np.asarray(rec.t) > 0.8
    np.testing.assert_allclose(np.asarray(rec.env_wrench_w)[last, 2], 5.0, atol=0.1)
    assert float(np.max(np.abs(np.asarray(metrics.internal_series(rec))[last, :, :3]))) < 0.3


# ------------------------------------------------------------------ the shipped tuned gains


def test_the_tuned_gains_ship_for_fig4_and_the_aloha_experiments_and_only_there(tmp_path, capsys):
    """``--gains tuned`` reads the experiment's shipped file; an experiment without one is
    refused in one line before anything runs, with nothing written."""
    from objimp_jax import cli

    assert sorted(paper.TUNED_GAINS) == ["aloha-descent", "aloha-press", "fig4"]
    tuned_fig4 = config.load_gains_file(paper.tuned_gains_file("fig4"))
    fig4 = paper.make_gains(paper.get("fig4"), load_scene("dual_bar"), **tuned_fig4)
    assert float(fig4.kp[0]) == pytest.approx(1274.0219514725418, rel=1e-6)
    assert float(fig4.int_ki[0]) == pytest.approx(1.608, rel=1e-3)
    g = config.load_gains_file(paper.tuned_gains_file("aloha-descent"))
    gains = paper.make_gains(paper.get("aloha-descent"), load_scene("aloha_bar"), **g)
    assert float(gains.kp[0]) == pytest.approx(9464.78, rel=1e-6) and float(gains.kv[0]) > 100.0
    press = paper.get("aloha-press")
    g = paper.make_gains(press, load_scene("aloha_scale"), **config.load_gains_file(paper.tuned_gains_file(press.name)))
    paper_g = paper.make_gains(press, load_scene("aloha_scale"))
    assert not np.allclose(np.asarray(g.kv), np.asarray(paper_g.kv))  # tuned, not the paper's
    out = tmp_path / "out"
    assert cli.main(["reproduce", "fig5", "--gains", "tuned", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no tuned gains ship for 'fig5'" in err and not out.exists()


@pytest.mark.slow
@pytest.mark.xdist_group("aloha_bar")
def test_the_tuned_gains_hold_the_short_descent_tighter():
    """The short descent on the C engine with the shipped tuned gains: every bound passes
    and the peak position error is below the paper's gains' (measured: 3.3e-5 m against
    2.6e-4 m; the full descent: 0.99 um against 3.5 um)."""
    exp = shared.experiment("aloha-descent")
    tuned = api.run(exp, gains=config.load_gains_file(paper.tuned_gains_file("aloha-descent")), engine="c")
    m, m0 = tuned["metrics"], shared.run("aloha-descent", "c")["metrics"]
    assert bool(m["pass"]) and not bool(tuned["rollout"].diverged)
    assert float(np.max(m["pos_err_max_m"])) < 0.25 * float(np.max(m0["pos_err_max_m"]))


@pytest.mark.slow
@pytest.mark.xdist_group("aloha_scale")
def test_the_tuned_gains_press_the_short_press():
    """The short press on the C engine with the shipped tuned aloha-press gains: the contact
    is detected, the pressed force settles on 5 N and the internal force stays small over
    the whole run, the impact included (measured: within 0.008 N of 5 N, 0.263 N of peak
    internal force; the paper's gains 0.003 N and 0.261 N). The run is too short for the
    hold bound (2 s after contact)."""
    exp = shared.experiment("aloha-press")
    tuned = api.run(exp, gains=config.load_gains_file(paper.tuned_gains_file("aloha-press")), engine="c")
    out, m = tuned["rollout"], tuned["metrics"]
    assert not bool(out.diverged) and bool(np.asarray(out.records.in_contact)[-1])
    assert bool(m["pass_contact_force"]) and bool(m["pass_int_force"])
    last = np.asarray(out.records.t) > 0.8
    np.testing.assert_allclose(np.asarray(out.records.env_wrench_w)[last, 2], 5.0, atol=0.05)
    assert float(np.max(m["int_force_max_N"])) < 0.4
