"""The baseline object modules (``Gains.variant``): each obeys its definition, the law is
unchanged, and each holds the bar in the closed loop."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import cli, grasp, law, metrics, objects, params, se3
from objimp_jax.experiments import paper

G_WORLD = jnp.array([0.0, 0.0, -9.81])
OBJ = objects.ObjectParams(mass=jnp.asarray(0.5), inertia=jnp.diag(jnp.array([0.04, 0.001, 0.04])))
DT = 0.0022
I3 = np.eye(3)
BAR = grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]))


def _model(g, obj=OBJ):
    """The object module's model: gains ``g`` on the bar, with its grasps and gravity."""
    return law.LawModel(gains=g, obj=obj, grasps=BAR, g_world=G_WORLD, dt=DT)


def _rot(rng, scale=1.0):
    return se3.so3_exp(jnp.asarray(rng.normal(size=3) * scale))


def _measurement(rng, gs=BAR, F_grasp=None):
    """Object and wrists moving rigidly together; wrist wrenches from grasp components."""
    R_po, p_po = _rot(rng), jnp.asarray(rng.normal(size=3))
    V_o = jnp.asarray(rng.normal(size=6))
    R_cw = jnp.stack([_rot(rng, 0.5) for _ in range(gs.k)])
    p_cw = jnp.asarray(rng.normal(size=(gs.k, 3)) * 0.1)
    Wh = grasp.hand_map(R_cw, p_cw)
    ads = jax.vmap(se3.adjoint_inv)(gs.R_obj_grasp, gs.p_obj_grasp)
    V_h = jnp.linalg.solve(Wh.T, jnp.einsum("kij,j->ki", ads, V_o).reshape(-1)).reshape(gs.k, 6)
    R_pw, p_pw = jax.vmap(lambda R_oc, p_oc, R, p: se3.compose(*se3.compose(R_po, p_po, R_oc, p_oc), R, p))(
        gs.R_obj_grasp, gs.p_obj_grasp, R_cw, p_cw
    )
    f = jnp.asarray(rng.normal(size=gs.d)) if F_grasp is None else F_grasp
    F_w = (Wh @ jnp.asarray(gs.S) @ f).reshape(gs.k, 6)
    meas = law.Measurement(
        R_world_obj=R_po, p_world_obj=p_po, V_obj=V_o, R_world_wrist=R_pw, p_world_wrist=p_pw, V_wrist=V_h, F_wrist=F_w
    )
    return meas, Wh


def _command(rng, meas, r=None, gs=BAR):
    r = jnp.zeros(3) if r is None else jnp.asarray(r)
    return law.Command(
        R_d=meas.R_world_obj @ _rot(rng, 0.02),
        p_d=meas.p_world_obj + meas.R_world_obj @ r + jnp.asarray(rng.normal(size=3) * 0.01),
        V_d=jnp.asarray(rng.normal(size=6)),
        A_d=jnp.asarray(rng.normal(size=6)),
        F_d=jnp.asarray(rng.normal(size=6)),
        f_int_d=jnp.asarray(rng.normal(size=gs.d)),
        r_obj_contact=r,
    )


def _state(rng, gs=BAR):
    return law.ObjectState(
        int_integral=jnp.asarray(rng.normal(size=gs.d) * 0.1),
        acc_prev=jnp.asarray(rng.normal(size=6)),
        fext_filtered=jnp.zeros(6),
    )


def _run(variant, meas, cmd, state, obj=OBJ, **gains):
    g = params.make_gains(BAR, dtype=jnp.float64, variant=variant, **gains)
    return law.object_module(_model(g, obj), state, meas, cmd)


def _close(a, b, tol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=tol, atol=tol)


# --- one compiled module for every variant --------------------------------------------


@pytest.mark.slow
def test_per_world_variant_runs_each_worlds_own_module_in_one_batch():
    """Gains of every variant, made ``per_world`` and stacked, run under one ``vmap``; each
    world's outputs and state equal that variant's own (static) module."""
    rng = np.random.default_rng(7)
    meas, _ = _measurement(rng)
    cmd = _command(rng, meas, r=[0.0, 0.0, -0.03])
    state = _state(rng)
    gains = [params.make_gains(BAR, dtype=jnp.float64, variant=v, q_weights=(1.0, 2.0)) for v in params.VARIANTS]
    want = [law.object_module(_model(g), state, meas, cmd) for g in gains]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[params.per_world_variant(g) for g in gains])
    got = jax.jit(jax.vmap(lambda g: law.object_module(_model(g), state, meas, cmd)))(batch)
    for i, w in enumerate(want):
        jax.tree_util.tree_map(lambda a, b, i=i: _close(a[i], b), got, w)
    # the variants differ here, so the check above can fail
    assert not np.allclose(np.asarray(want[0][0].F_wrist_d), np.asarray(want[1][0].F_wrist_d))
    with pytest.raises(params.ObjimpError, match="variant_index: 1 names 'symmetric'"):
        params.validate_gains(gains[0].replace(variant_index=jnp.asarray(1, jnp.int32)), BAR)
    with pytest.raises(params.ObjimpError, match="variant_index: expected one integer"):
        params.validate_gains(params.per_world_variant(gains[0]).replace(variant_index=jnp.asarray(9)), BAR)


# --- the default is this law, unchanged ---------------------------------------------------


def test_default_variant_is_the_law_and_no_distribution_reduces_to_it_at_the_centre():
    rng = np.random.default_rng(0)
    meas, _ = _measurement(rng)
    cmd, st = _command(rng, meas), _state(rng)
    assert params.make_gains(BAR).variant == params.VARIANT_LAW == "object_impedance"
    default, _ = law.object_module(_model(params.make_gains(BAR, dtype=jnp.float64)), st, meas, cmd)
    nodist, _ = _run("no_distribution", meas, cmd, st)
    for f in dataclasses.fields(default):
        # With C at the centre of mass and Q = I, Schneider–Cannon is this law exactly.
        _close(getattr(default, f.name), getattr(nodist, f.name))
    # ... and the law keeps its eq. 15 split: the hands apply exactly the net wrench.
    R_cw, p_cw = law.grasp_wrist_poses(BAR, meas)
    W_SSH = grasp.wrist_to_net_map(BAR, R_cw, p_cw)
    _close(W_SSH @ default.F_wrist_d.reshape(-1), default.F_net_d, 1e-8)
    # Away from the centre the two differ (so the equality above can fail).
    away = cmd.replace(r_obj_contact=jnp.array([0.0, 0.1, -0.05]))
    off, _ = _run("object_impedance", meas, away, st)
    off_nd, _ = _run("no_distribution", meas, away, st)
    assert np.abs(np.asarray(off.F_wrist_d - off_nd.F_wrist_d)).max() > 1e-3


# --- symmetric ----------------------------------------------------------------------------


def test_symmetric_net_wrench_ignores_the_object_model_but_its_weight():
    rng = np.random.default_rng(1)
    meas, _ = _measurement(rng)
    cmd, st = _command(rng, meas), _state(rng)
    a, _ = _run("symmetric", meas, cmd, st)
    other_inertia = objects.ObjectParams(mass=OBJ.mass, inertia=jnp.diag(jnp.array([1.0, 2.0, 3.0])))
    b, _ = _run("symmetric", meas, cmd, st, obj=other_inertia)
    for name in ("F_net_d", "F_wrist_d", "Vdot_wrist_d"):
        _close(getattr(a, name), getattr(b, name))
    heavier = objects.ObjectParams(mass=OBJ.mass + 2.0, inertia=OBJ.inertia)
    c, _ = _run("symmetric", meas, cmd, st, obj=heavier)
    g_body = meas.R_world_obj.T @ G_WORLD
    _close(c.F_net_d - a.F_net_d, jnp.concatenate([-2.0 * g_body, jnp.zeros(3)]))
    # No inertia feed-forward: the commanded acceleration moves the hands, not the wrench.
    d, _ = _run("symmetric", meas, cmd.replace(A_d=cmd.A_d + 5.0), st)
    _close(d.F_net_d, a.F_net_d)
    assert np.abs(np.asarray(d.Vdot_wrist_d - a.Vdot_wrist_d)).max() > 1.0
    # The law does feed the object's inertia forward (so this test can tell them apart).
    e1, _ = _run("object_impedance", meas, cmd, st)
    e2, _ = _run("object_impedance", meas, cmd.replace(A_d=cmd.A_d + 5.0), st)
    assert np.abs(np.asarray(e2.F_net_d - e1.F_net_d)).max() > 1.0


def test_symmetric_wrench_is_the_pd_plus_gravity_split_equally():
    rng = np.random.default_rng(2)
    meas, _ = _measurement(rng)
    cmd, st = _command(rng, meas), _state(rng)
    g = params.make_gains(BAR, dtype=jnp.float64)
    out, _ = _run("symmetric", meas, cmd, st)
    R = meas.R_world_obj
    delta = se3.pose_error(R, meas.p_world_obj, cmd.R_d, cmd.p_d)
    g_body = R.T @ G_WORLD
    F_d_body = se3.block_diag_rot(R).T @ cmd.F_d
    expect = (
        g.kp * delta + g.kv * (cmd.V_d - meas.V_obj) - F_d_body + jnp.concatenate([-OBJ.mass * g_body, jnp.zeros(3)])
    )
    _close(out.F_net_d, expect)
    # Equal (Moore–Penrose) split whatever q_weights; the hands apply exactly F_net_d.
    skew, _ = _run("symmetric", meas, cmd, st, q_weights=(1.0, 5.0))
    _close(skew.F_wrist_d, out.F_wrist_d)
    R_cw, p_cw = law.grasp_wrist_poses(BAR, meas)
    _close(grasp.wrist_to_net_map(BAR, R_cw, p_cw) @ out.F_wrist_d.reshape(-1), out.F_net_d, 1e-8)
    law_q1, _ = _run("object_impedance", meas, cmd, st)
    law_q5, _ = _run("object_impedance", meas, cmd, st, q_weights=(1.0, 5.0))
    assert np.abs(np.asarray(law_q5.F_wrist_d - law_q1.F_wrist_d)).max() > 1e-3


# --- no_distribution ----------------------------------------------------------------------


def test_no_distribution_ignores_the_contact_point_and_q():
    rng = np.random.default_rng(3)
    meas, _ = _measurement(rng)
    st = _state(rng)
    base = _command(rng, meas)  # a command of the centre of mass (r = 0)

    def at(r):
        """The same target of O, written as a command of C at r."""
        r = jnp.asarray(r)
        Ad_co = se3.adjoint_inv(jnp.eye(3), r)
        return base.replace(p_d=base.p_d + base.R_d @ r, V_d=Ad_co @ base.V_d, A_d=Ad_co @ base.A_d, r_obj_contact=r)

    c1, c2 = at([0.0, 0.0, -0.05]), at([0.1, 0.3, 0.02])
    a, _ = _run("no_distribution", meas, c1, st)
    b, _ = _run("no_distribution", meas, c2, st, q_weights=(1.0, 4.0))
    for name in ("F_wrist_d", "Vdot_wrist_d", "F_net_d", "F_ext_hat"):
        _close(getattr(a, name), getattr(b, name))
    la, _ = _run("object_impedance", meas, c1, st)
    lb, _ = _run("object_impedance", meas, c2, st)
    assert np.abs(np.asarray(la.F_wrist_d - lb.F_wrist_d)).max() > 1e-3  # the law does use C


# --- master_slave -------------------------------------------------------------------------


def test_master_is_position_controlled_with_no_force_term():
    rng = np.random.default_rng(4)
    meas, _ = _measurement(rng)
    cmd, st = _command(rng, meas, r=[0.0, 0.1, -0.02]), _state(rng)
    out, _ = _run("master_slave", meas, cmd, st)
    _close(out.F_wrist_d[0], jnp.zeros(6), 0)
    # The master's acceleration: feed-forward of the commanded object acceleration (what the
    # symmetric module asks of every hand) plus a PD on its own wrist pose.
    ff, _ = _run("symmetric", meas, cmd, st)
    g = params.make_gains(BAR, dtype=jnp.float64)
    kp = g.kp / g.ideal_mass
    kv = 2.0 * jnp.sqrt(kp)
    R_po, p_po = meas.R_world_obj, meas.p_world_obj
    R_pw, p_pw = meas.R_world_wrist[0], meas.p_world_wrist[0]
    R_ow, p_ow = se3.compose(*se3.inverse(R_po, p_po), R_pw, p_pw)  # wrist on the object (rigid)
    r = cmd.r_obj_contact
    R_w_d, p_w_d = se3.compose(cmd.R_d, cmd.p_d - cmd.R_d @ r, R_ow, p_ow)
    V_o_d = se3.adjoint(jnp.eye(3), r) @ cmd.V_d
    V_w_d = se3.adjoint_inv(R_ow, p_ow) @ V_o_d
    expect = ff.Vdot_wrist_d[0] + kp * se3.pose_error(R_pw, p_pw, R_w_d, p_w_d) + kv * (V_w_d - meas.V_wrist[0])
    _close(out.Vdot_wrist_d[0], expect, 1e-8)
    _close(out.Vdot_wrist_d[1], ff.Vdot_wrist_d[1])  # the slave: feed-forward only


def test_slave_force_loop_drives_its_wrench_to_the_equal_share():
    rng = np.random.default_rng(5)
    meas, _ = _measurement(rng)
    cmd = _command(rng, meas)
    R = meas.R_world_obj
    F_load = jnp.concatenate([-OBJ.mass * (R.T @ G_WORLD), jnp.zeros(3)]) - se3.block_diag_rot(R).T @ cmd.F_d
    f_share = grasp.weighted_pinv(grasp.grasp_matrix(BAR), jnp.ones(12)) @ F_load
    zero = law.init_object_state(BAR, jnp.float64)
    # Measured wrench at the share: the slave is asked for exactly its share, the integral stays.
    meas_at, _ = _measurement(np.random.default_rng(5), F_grasp=f_share)
    out, st = _run("master_slave", meas_at, cmd, zero)
    _close(out.F_wrist_d[1], meas_at.F_wrist[1], 1e-8)
    _close(st.int_integral, jnp.zeros(12), 1e-10)
    # Measured below the share: the PI asks for more, in proportion to the error.
    meas_lo, Wh = _measurement(np.random.default_rng(5), F_grasp=0.5 * f_share)
    g = params.make_gains(BAR, dtype=jnp.float64)
    out_lo, st_lo = _run("master_slave", meas_lo, cmd, zero)
    err = (0.5 * f_share)[6:]
    expect = f_share[6:] + g.int_kp[6:] * err + g.int_ki[6:] * err * DT
    f_cmd = (jnp.linalg.solve(Wh, out_lo.F_wrist_d.reshape(-1)))[6:]
    _close(f_cmd, expect, 1e-8)
    _close(st_lo.int_integral[:6], jnp.zeros(6), 0)  # the master has no force loop


# --- closed loop ---------------------------------------------------------------------------------

# Each baseline on the short fig4 of tests/shared.py (C engine, float64); tests/golden.json
# pins every metric of each run. Measured (the law: fig4/c): peak position error along Z
# 0.26 mm (law, no_distribution), 0.53 mm (symmetric: no inertia feed-forward), 0.18 mm
# (master_slave: the master is position controlled); peak internal force along Y 0.10 N,
# 0.10 N, 0.75 N, 0.91 N.
DISTINCT = {"symmetric": "int_force_max_N", "master_slave": "int_moment_max_Nm", "no_distribution": "int_force_max_N"}


@pytest.mark.slow
@pytest.mark.xdist_group("dual_bar")
@pytest.mark.parametrize("variant", ["symmetric", "master_slave", "no_distribution"])
def test_each_variant_holds_the_bar(variant):
    import shared

    out = shared.variant_run(variant)["rollout"]
    law_run = shared.run("fig4", "c")["rollout"]
    m = metrics.free_motion_metrics(out.records)
    m_law = metrics.free_motion_metrics(law_run.records)
    rec = out.records
    assert not bool(out.diverged) and not bool(out.saturated)
    # The bar went down the 1.5 cm it was told to, within the paper's 1 mm on every axis.
    dz = float(rec.obj_pos[0, 2] - rec.obj_pos[-1, 2])
    assert dz == pytest.approx(0.015, abs=2 * float(np.max(np.asarray(m["pos_err_max_m"]))))
    assert np.max(np.asarray(m["pos_err_max_m"])) < metrics.POS_ERR_BOUND
    # ... held by both hands: together they carry its weight while it is held still before
    # the move, once master/slave's start-up transient has passed (at 5 ms its hands carry
    # 0.9 % too little, at 25 ms 0.1 %): within 0.3 %, not dropped or thrown.
    still = (np.asarray(rec.t) > 0.025) & (np.asarray(rec.t) < 0.045)
    f_up = np.asarray(rec.grasp_wrench_w[:, :, 2]).sum(axis=1)[still]
    mass = float(shared.run("fig4", "c")["scene"].nominal.obj.mass)
    np.testing.assert_allclose(f_up, mass * 9.81, rtol=3e-3)
    # The symmetric and master/slave modules are told apart from the law by the closed loop
    # (not only by their unit tests); no_distribution is the law here, C at the centre of
    # mass and Q = I (Schneider–Cannon reduces to it), to rounding.
    for k in ("pos_err_max_m", "int_force_max_N", "int_moment_max_Nm"):
        a, b = np.asarray(m[k]), np.asarray(m_law[k])
        if variant == "no_distribution":
            # (measured: 8.8e-12 N on an internal force of 0.1 N, 6.4e-12 N m on a moment of
            # 2.9e-3 N m: 2.2e-9 of the largest component)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-8 * float(b.max()), err_msg=k)
        elif k == DISTINCT[variant]:
            assert np.abs(a - b).max() > 0.1 * b.max(), (k, a, b)


# --- the runner ---------------------------------------------------------------------------


def test_runner_speeds_and_refusals(tmp_path, capsys):
    from objimp_jax.experiments.baselines import run

    base = paper.get("fig5")
    for s in run.SPEEDS:
        e = run.scaled_experiment("fig5", s, quick=False)
        assert e.move["T"] == pytest.approx(base.move["T"] / s) and e.move["dp"] == base.move["dp"]
        assert e.duration == base.duration  # one horizon, one compile, for every speed
    q = run.scaled_experiment("fig4", 2, quick=True)
    assert q.move["T"] == pytest.approx(run.QUICK_FRACTION * paper.get("fig4").move["T"] / 2)
    assert q.duration == pytest.approx(run.QUICK_T0 + q.move["T"] + run.QUICK_HOLD)
    out = tmp_path / "o"
    assert cli.main(["baselines", "--out", str(out), "--controllers", "law", "pid"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown controller 'pid'" in err and "\n" not in err and not out.exists()
    # --quick with --device gpu: refused by the options' check, whether or not a GPU is there
    # (cli.main would first configure JAX for the GPU, or refuse a machine without one).
    from objimp_jax.errors import ObjimpError

    with pytest.raises(ObjimpError, match=r"^--quick is the CPU path"):
        run.check_args(cli.build_parser().parse_args(["baselines", "--out", str(out), "--quick", "--device", "gpu"]))
    assert not out.exists()


def test_merge_adds_another_runs_cells_and_the_table_names_their_run(tmp_path):
    """``--merge``: cells of an earlier run with other settings join the table (this run's
    cells win where both have one), each row names its run, and a folder without a
    readable results.json is refused in one line."""
    import json

    from objimp_jax.experiments.baselines import report, run

    def doc(device, worlds, cells):
        st = {"device": device, "quick": False, "worlds": worlds, "seed": 0, "precision": "float32"}
        head = {"settings": st, "command": f"run {device}", "date_utc": "d", "machine": "m",
                "versions": {"jax": "j", "mujoco": "mj"}, "wall_s": 1.0}  # fmt: skip
        return head, {f"{e}_1x_{c}": {"experiment": e, "speed": 1, "controller": c, "settings": st,
                                      "int_force_max_N": v, "nominal_pass": True, "nominal_diverged": False,
                                      "contact_force_err_max_N": v} for e, c, v in cells}  # fmt: skip

    h_cpu, c_cpu = doc("cpu", 4, [("fig5", "law", 0.5), ("fig5", "symmetric", 4.0), ("fig4", "law", 9.0)])
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "results.json").write_text(json.dumps({**h_cpu, "cells": c_cpu}))
    h_gpu, cells = doc("gpu", 256, [("fig4", "law", 0.1)])
    also = {}
    heads = run._merge(tmp_path / "cpu", cells, also)
    assert heads == [h_cpu] and cells["fig4_1x_law"]["int_force_max_N"] == 0.1  # this run's cell kept
    assert list(also) == ["cpu-fig4_1x_law"] and also["cpu-fig4_1x_law"]["int_force_max_N"] == 9.0
    assert {"fig5_1x_law", "fig5_1x_symmetric"} <= set(cells)
    doc = {"runs": [h_gpu, *heads], "cells": cells, "also": also}
    md = report.table(doc)
    rows = {r.split("|")[1].strip() + r.split("|")[3].strip(): r for r in md.splitlines()[2:]}
    assert rows["fig4this law (Q = I)"].rstrip().endswith("| 1 |")
    assert rows["fig5symmetric, no object dynamics"].rstrip().endswith("| 2 |")
    assert report.table(doc, also).splitlines()[2].rstrip().endswith("| 2 |")
    assert "MuJoCo C engine" in report.describe(h_cpu["settings"]) and "256" in report.describe(h_gpu["settings"])
    with pytest.raises(params.ObjimpError, match=r"no readable results\.json"):
        run._merge(tmp_path / "missing", {}, {})


@pytest.mark.slow
@pytest.mark.xdist_group("dual_bar")
def test_objimp_baselines_end_to_end_on_the_quick_fig4(tmp_path, capsys):
    """``objimp baselines --quick`` through the command line's ``main``: fig4 at 1x, the law
    with Q = I and with Q = diag(1, 3), the nominal worlds only (Monte Carlo worlds cost a
    C-engine run each; ``test_sweep.py`` runs ``objimp montecarlo``). A cell per controller
    with the run's settings, the table and the plot; the law's nominal world is the quick
    fig4 itself (``api.run`` on the C engine, the reproductions' path) to round-off."""
    import json

    import objimp_jax as oj
    from objimp_jax.experiments.baselines import run

    out = tmp_path / "bl"
    argv = ["baselines", "--out", str(out), "--quick", "--experiments", "fig4", "--speeds", "1", "--worlds", "0",
            "--controllers", "law", "law_q_nonuniform"]  # fmt: skip
    assert cli.main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    assert set(doc["cells"]) == {"fig4_1x_law", "fig4_1x_law_q_nonuniform"}
    settings = {"device": "cpu", "quick": True, "worlds": 0, "seed": 0, "precision": "float64"}
    for name, cell in doc["cells"].items():
        assert cell["settings"] == settings and cell["experiment"] == "fig4" and cell["speed"] == 1, name
        assert not cell["nominal_diverged"] and "mc" not in cell, name
    law, q = doc["cells"]["fig4_1x_law"], doc["cells"]["fig4_1x_law_q_nonuniform"]
    ref = oj.run(run.scaled_experiment("fig4", 1, quick=True), engine="c")["metrics"]
    # two paths of one float64 C-engine world: equal to rounding (tests/test_sweep.py's _rounding)
    assert law["pos_err_max_mm"] == pytest.approx(1e3 * np.max(ref["pos_err_max_m"]), abs=6e-7)
    assert law["int_force_max_N"] == pytest.approx(np.max(ref["int_force_max_N"]), abs=1.5e-6)
    assert law["int_moment_max_Nm"] == pytest.approx(np.max(ref["int_moment_max_Nm"]), abs=1.5e-6)
    assert law["nominal_pass"]
    # Q reached the loop: the weighted split's uneven part is internal force to the metric's
    # unweighted projector (measured 1.20 N against the law's 0.10 N), so the paper's bound fails.
    assert q["int_force_max_N"] > 5 * law["int_force_max_N"] and not q["nominal_pass"]
    table = (out / "RESULTS.md").read_text()
    for label in ("this law (Q = I)", "this law, Q = diag(1, 3) per arm"):
        assert f"| fig4 | 1x | {label} |" in table
    assert (out / "baselines.png").stat().st_size > 1000
