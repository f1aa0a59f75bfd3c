"""scenes/triple_*.xml: three arms on a plate with every grasp type; the grasp set comes
from the scene, a set that cannot control the object is refused, and the law holds the
plate with point and frictionless contacts (short C-engine runs)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from objimp_jax import arm, c_loop, cli, controller, grasp, metrics, plant, records, se3
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene, scene_from_model
from objimp_jax.scenes import scene_path
from objimp_jax.scenes.builder import SLIDER_ARMATURE

KINDS = {
    "triple_rigid": ("rigid", "rigid", "rigid"),
    "triple_point": ("point", "point", "point"),
    "triple_mixed": ("rigid", "point", "point"),
    "triple_frictionless": ("rigid", "rigid", "frictionless"),
}
PLATE_MASS = 0.75
PLATE_RADIUS = 0.35
ARMS = ("a", "b", "c")

# Placement margins at home (scenes/README.md): each arm as the dual scenes' left arm.
HOME_MIN_SIGMA = 0.24
HOME_MIN_LIMIT_DEG = 42.0
HOME_MIN_ABS_Q5_DEG = 45.0  # wrist singularity at q5 = 0
EQ_TOL = 1e-9
STATIC_DRIFT = 1e-6  # m in 0.1 s with the weight shared and no internal force

SHARE_TOL = 0.1  # N, a held hand's force against the law's distribution (measured 0.052 N, 1.4 %)
SHORT_RUN_S = 0.3  # the push checks: the start and the first part of the descent


def _home(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return d


@pytest.mark.parametrize("name", list(KINDS))
def test_grasp_types_come_from_the_scene(name):
    scene = load_scene(name)
    assert scene.k == 3
    assert scene.nominal.grasps.kinds == KINDS[name]
    assert scene.nominal.grasps.d == sum({"rigid": 6, "point": 3, "frictionless": 1}[kd] for kd in KINDS[name])
    assert float(scene.nominal.obj.mass) == pytest.approx(PLATE_MASS)
    # Grasp points on the rim, 120 degrees apart.
    p = np.asarray(scene.nominal.grasps.p_obj_grasp)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), PLATE_RADIUS, rtol=1e-12)
    np.testing.assert_allclose(p.sum(axis=0), 0.0, atol=1e-12)


def test_frictionless_normal_points_into_the_plate_along_the_radius():
    scene = load_scene("triple_frictionless")
    i = scene.nominal.grasps.kinds.index("frictionless")
    n_obj = np.asarray(scene.nominal.grasps.R_obj_grasp[i]) @ np.asarray(scene.nominal.grasps.normals[i])
    p = np.asarray(scene.nominal.grasps.p_obj_grasp[i])
    np.testing.assert_allclose(n_obj, -p / np.linalg.norm(p), atol=1e-12)
    # S of that grasp: force along the normal only, no moment.
    S_i = scene.nominal.grasps.S_blocks[i]
    assert S_i.shape == (6, 1)
    np.testing.assert_allclose(S_i[3:], 0.0)


@pytest.mark.parametrize("name", list(KINDS))
def test_home_is_constraint_free_and_well_conditioned(name):
    scene = load_scene(name)
    m = scene.model
    d = _home(m)
    is_eq = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert np.abs(d.efc_pos[is_eq]).max() < EQ_TOL
    for i, a in enumerate(scene.arms):
        q = d.qpos[a.qpos_adr]
        J = jax.tree_util.tree_map(lambda x, i=i: x[i], scene.nominal.arms).body_jacobian(jnp.asarray(q))
        # The tool-frame Jacobian: its smallest singular value is not the wrist centre's,
        # but it vanishes at the same singularities.
        assert float(arm.min_singular_value(J)) > 0.1
        lo, hi = m.jnt_range[[m.joint(f"{a.prefix}j{j}").id for j in range(1, 7)]].T
        assert np.degrees(np.min(np.minimum(q - lo, hi - q))) > HOME_MIN_LIMIT_DEG
        assert abs(np.degrees(q[4])) > HOME_MIN_ABS_Q5_DEG


@pytest.mark.parametrize("name", ["triple_rigid", "triple_point"])
def test_statics_weight_shared_by_three_hands(name):
    """Each arm holds its own weight and pushes a third of the plate's up at its ft point:
    nothing moves and each sensor reads that third (no moment through a point contact)."""
    m = load_scene(name, coulomb_scale=1.0).model
    d = _home(m)
    n_arm = 18
    share = PLATE_MASS * 9.81 / 3
    ctrl = d.qfrc_bias[:n_arm].copy()
    jacp = np.zeros((3, m.nv))
    for s in ARMS:
        mujoco.mj_jacSite(m, d, jacp, None, m.site(f"{s}_ft").id)
        ctrl += jacp[:, :n_arm].T @ np.array([0.0, 0.0, share])
    d.ctrl[:] = ctrl
    p0 = d.body("bar").xpos.copy()
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert np.abs(d.body("bar").xpos - p0).max() < STATIC_DRIFT
    for s in ARMS:
        force = d.sensordata[m.sensor(f"{s}_ft_force").adr[0] :][:3]
        torque = d.sensordata[m.sensor(f"{s}_ft_torque").adr[0] :][:3]
        np.testing.assert_allclose(force, [0.0, 0.0, -share], atol=1e-3)  # z_ft points down
        assert np.abs(torque).max() < 1e-3


RANK_MESSAGE = (
    "grasp set (point, point) cannot control all six object directions: "
    "it cannot turn the object about the axis along (0, 1, 0) through (0, 0, 0)"
)


def test_two_point_contacts_are_refused_with_the_rank_message():
    """Two point contacts cannot turn the object about the line through them."""
    with pytest.raises(ObjimpError) as e:
        load_scene("dual_point_bad")
    assert str(e.value) == RANK_MESSAGE


def test_cli_refuses_an_experiment_on_that_scene_in_one_line(monkeypatch, capsys, tmp_path):
    bad = dataclasses.replace(paper.get("fig4"), name="fig4-point", scene="dual_point_bad")
    monkeypatch.setitem(paper.EXPERIMENTS, bad.name, bad)
    out = tmp_path / "out"
    assert cli.main(["reproduce", bad.name, "--out", str(out), "--engine", "c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"objimp: error: {RANK_MESSAGE}"
    assert not out.exists()


def test_slider_with_one_slide_joint_is_refused(monkeypatch):
    path = scene_path("triple_frictionless")
    xml = path.read_text()
    joint = '<joint name="contact_c_along" type="slide" axis="-0.5 -0.8660254037844386 0" armature="0.05"/>'
    assert joint in xml
    xml = xml.replace(joint, "")
    xml = xml.replace('1 0 0 0 0 0"/>', '1 0 0 0 0"/>')
    monkeypatch.chdir(path.parent)  # the include and the arm asset resolve from here
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ObjimpError, match="exactly two slide joints"):
        scene_from_model("bad", m)


def _shipped_slider_armature() -> float:
    m = load_scene("triple_frictionless").model
    arm = {float(m.dof_armature[m.joint(j).dofadr[0]]) for j in ("contact_c_up", "contact_c_along")}
    assert len(arm) == 1
    return arm.pop()


def test_regression_soft_slider_connect_is_refused(monkeypatch):
    """Issue 17: a slider without armature makes MuJoCo regularise the connect by the
    slider's own inverse inertia, 460 times the mobility along the normal; the loader
    refuses it, naming both numbers. The shipped slider loads (0.05 of it)."""
    path = scene_path("triple_frictionless")
    xml = path.read_text()
    assert xml.count(' armature="0.05"') == 2
    monkeypatch.chdir(path.parent)
    m = mujoco.MjModel.from_xml_string(xml.replace(' armature="0.05"', ""))
    with pytest.raises(ObjimpError, match=r"regularises the connect .* by 673 against a mobility of 1\.46 .*armature"):
        scene_from_model("bare_slider", m)
    load_scene("triple_frictionless")


SQUEEZE_N = 2.0  # each hand pushes on the box with this force (N)
HAND_KG, BOX_KG = 2.0, 1.0
SETTLE_S = 0.02  # ten time constants of the equalities' solref (0.002 s)


def _squeezed_box(armature: float, F_box_y: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 1 kg box, free, no gravity, between two 2 kg hands on slides along x, each tied by a
    connect to a slider on the box (slides along y and z with ``armature``): two
    frictionless contacts with normal x, as the shipped scene's (same equality settings).
    The hands push towards each other with ``SQUEEZE_N`` from rest at t = 0, and a force
    ``F_box_y`` pushes the box along the contact plane.

    Returns:
      t (n,), the left contact's normal force (n,) (the constraint's push back on the left
      hand, N), and the box's position (n, 3).
    """

    def slider(s, x):
        return f"""<body name="slider_{s}" pos="{x} 0 0">
          <joint name="{s}_y" type="slide" axis="0 1 0" armature="{armature}"/>
          <joint name="{s}_z" type="slide" axis="0 0 1" armature="{armature}"/>
          <inertial pos="0 0 0" mass="1e-5" diaginertia="1e-11 1e-11 1e-11"/>
          <site name="contact_{s}"/></body>"""

    def hand(s, x):
        return f"""<body name="hand_{s}" pos="{x} 0 0"><joint name="hand_{s}_x" type="slide" axis="1 0 0"/>
          <inertial pos="0 0 0" mass="{HAND_KG}" diaginertia="0.01 0.01 0.01"/><site name="hand_{s}"/></body>"""

    eq = 'solref="0.002 1" solimp="0.99 0.999 0.001"'
    xml = f"""<mujoco><option timestep="1e-4" integrator="implicitfast" gravity="0 0 0"/>
      <worldbody>
        <body name="box"><freejoint/><inertial pos="0 0 0" mass="{BOX_KG}" diaginertia="0.01 0.01 0.01"/>
          {slider("l", -0.1)}{slider("r", 0.1)}</body>
        {hand("l", -0.1)}{hand("r", 0.1)}
      </worldbody>
      <equality>
        <connect site1="contact_l" site2="hand_l" {eq}/><connect site1="contact_r" site2="hand_r" {eq}/>
      </equality>
      <actuator><motor joint="hand_l_x"/><motor joint="hand_r_x"/></actuator></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.ctrl[:] = [SQUEEZE_N, -SQUEEZE_N]
    d.xfrc_applied[m.body("box").id, 1] = F_box_y
    dof, box = m.joint("hand_l_x").dofadr[0], m.body("box").id
    f, p = [], []
    for _ in range(3000):
        mujoco.mj_step(m, d)
        f.append(-d.qfrc_constraint[dof])
        p.append(d.xpos[box].copy())
    return np.arange(1, 3001) * m.opt.timestep, np.array(f), np.array(p)


def test_regression_soft_slider_connect_two_frictionless_contacts_squeeze_a_box():
    """Issue 17, solved by hand: two hands squeeze a box through frictionless contacts with
    2 N each. The internal force is that one number: each contact carries 2 N along its
    normal and the box does not move. With the shipped slider's armature it settles within
    ten constraint time constants and stays (measured: within 7e-5 N); with a bare slider
    the same squeeze swings between 0.1 and 5 N. Along the contact plane the box stays free:
    a force on it moves it with the acceleration ``F / (m_box + 2 armature)``, the armature's
    only effect (the sliders' relative motion)."""
    a = _shipped_slider_armature()
    t, f, p = _squeezed_box(a)
    settled = t >= SETTLE_S
    assert np.abs(f[settled] - SQUEEZE_N).max() < 3e-4
    assert np.abs(p).max() < 1e-9
    t, f, _ = _squeezed_box(0.0)
    assert np.abs(f[settled] - SQUEEZE_N).max() > 0.5 * SQUEEZE_N
    assert f[settled].min() < 0.2 * SQUEEZE_N  # the contact nearly lets go, and pushes back
    F_y = 0.5
    t, f, p = _squeezed_box(a, F_box_y=F_y)
    acc = 2 * p[-1, 1] / t[-1] ** 2
    np.testing.assert_allclose(acc, F_y / (BOX_KG + 2 * (a + 1e-5)), rtol=2e-3)
    assert np.abs(f[settled] - SQUEEZE_N).max() < 3e-4


def transmitted_internal_force(grasps: grasp.GraspSet, rec) -> np.ndarray:
    """(T, d) internal part of the hands' *transmitted* wrench components, in grasp axes,
    computed here in numpy from the definition (the reference for
    :func:`objimp_jax.metrics.internal_series` with a grasp set).

    Each true hand wrench (world axes, about its grasp point) is taken to its grasp frame,
    only the components its grasp can transmit are kept (``Sᵀ``), and the part in the null
    space of ``W_S`` (Moore–Penrose, at the nominal grasp geometry) is the internal one.
    """
    W_S = np.asarray(grasp.grasp_matrix(grasps))
    N = np.eye(grasps.d) - np.linalg.pinv(W_S) @ W_S
    S = grasps.S
    R_og = np.asarray(grasps.R_obj_grasp)
    out = []
    for q, F in zip(np.asarray(rec.obj_quat), np.asarray(rec.grasp_wrench_w), strict=True):
        R_wo = np.zeros(9)
        mujoco.mju_quat2Mat(R_wo, q)
        F_c = [
            np.concatenate([(R_wo.reshape(3, 3) @ R).T @ F[i, :3], (R_wo.reshape(3, 3) @ R).T @ F[i, 3:]])
            for i, R in enumerate(R_og)
        ]
        out.append(N @ (S.T @ np.concatenate(F_c)))
    return np.stack(out)


@functools.cache
def _all_types_scene():
    """triple_frictionless with arm b's weld turned into a connect: rigid a, point b,
    frictionless c, one grasp of each type."""
    m = load_scene("triple_frictionless", coulomb_scale=paper.get("tri-frictionless").coulomb_scale).model
    m.eq_type[m.equality("weld_b").id] = mujoco.mjtEq.mjEQ_CONNECT
    return scene_from_model("triple_all_types", m)


@functools.cache
def _all_types_run(experiment: str = "tri-frictionless", push_ramp: float | None = None, pi: bool = True):
    """A short closed loop on :func:`_all_types_scene` with the task of ``experiment`` (its
    push built up over ``push_ramp`` s if given), the paper's internal-force PI on or off.
    All runs share the compiled controller (same scene structure)."""
    exp = dataclasses.replace(paper.get(experiment), duration=SHORT_RUN_S)
    if push_ramp is not None:
        exp = dataclasses.replace(exp, move={**exp.move, "push_ramp": push_ramp})
    scene = _all_types_scene()
    timing = paper.timing_for(exp)
    gains = paper.make_gains(exp, scene, dtype=jnp.float64, **({} if pi else dict(int_kp=0.0, int_ki=0.0)))
    ctrl = controller.nominal_controller(scene, gains, timing, jnp.float64)
    task = paper.build_task(exp, scene, jnp.float64)
    n = round(exp.duration / (timing.arm_every * scene.dt))
    return scene, task, c_loop.run_c(scene, ctrl, task, timing, n)


@functools.cache
def _all_types_short_run():
    """The short tri-frictionless of tests/shared.py (1.5 cm down in 0.15 s from t = 0.05 s)
    on :func:`_all_types_scene`, C engine, float64."""
    import shared

    exp = shared.experiment("tri-frictionless")
    scene = _all_types_scene()
    timing = paper.timing_for(exp)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=jnp.float64), timing, jnp.float64)
    task = paper.build_task(exp, scene, jnp.float64)
    n = round(exp.duration / (timing.arm_every * scene.dt))
    return scene, task, c_loop.run_c(scene, ctrl, task, timing, n)


@pytest.mark.slow
def test_law_holds_the_plate_with_every_grasp_type():
    """The unchanged law, grasp set from the scene: the plate starts down its path within
    figure 4's bounds (internal force of the transmitted components), and each contact
    passes only what its type allows (wrist sensors)."""
    scene, task, out = _all_types_short_run()
    assert scene.nominal.grasps.kinds == ("rigid", "point", "frictionless")
    assert not bool(out.diverged) and not bool(out.saturated)
    m = metrics.free_motion_metrics(out.records)
    assert np.all(np.asarray(m["pos_err_max_m"]) < metrics.POS_ERR_BOUND)
    rec = out.records
    # The plate went down the 1.5 cm it was told to, to within its tracking error (so the
    # checks below are not of a plate at rest).
    dz = float(rec.obj_pos[0, 2] - rec.obj_pos[-1, 2])
    assert dz == pytest.approx(0.015, abs=2 * float(np.max(np.asarray(m["pos_err_max_m"]))))
    np.testing.assert_array_equal(np.asarray(task.f_int_d), 0.0)
    # No internal force commanded: the recorded command is zero, so the metric is the
    # split of the true wrenches (tests/test_metrics.py).
    np.testing.assert_array_equal(np.asarray(rec.grasp_wrench_cmd_w), 0.0)
    ref = transmitted_internal_force(scene.nominal.grasps, rec)
    assert np.abs(ref).max() < metrics.INT_FORCE_BOUND
    # The metric's split of the transmitted components (at the actual pose, reported in
    # world axes) has the same size per grasp as the reference's; the six-axis split
    # counts more (the weight the frictionless hand cannot carry).
    got = np.asarray(metrics.internal_series(rec, scene.nominal.grasps))  # (T, k, 6)
    comp = np.split(ref, np.cumsum(scene.nominal.grasps.dims)[:-1], axis=1)
    for i, c in enumerate(comp):
        np.testing.assert_allclose(np.linalg.norm(got[:, i], axis=1), np.linalg.norm(c, axis=1), atol=2e-3)
    assert np.abs(np.asarray(metrics.internal_series(rec))[..., :3]).max() > 2 * np.abs(got[..., :3]).max()
    m_t = metrics.free_motion_metrics(rec, grasps=scene.nominal.grasps)
    assert bool(m_t["pass_int_force"]) and float(np.max(m_t["int_force_max_N"])) < metrics.INT_FORCE_BOUND
    f_w = np.asarray(rec.grasp_wrench_w[:, :, :3])
    # Point contact (b): no moment about it, and while the plate is held still (before the
    # move) it carries the share of the weight that the law's distribution gives it: the
    # minimum-norm transmitted components (Q = I) of the plate's weight, m g up.
    assert np.abs(np.asarray(rec.grasp_wrench_w[:, 1, 3:])).max() < 1e-3
    W_S = np.asarray(grasp.grasp_matrix(scene.nominal.grasps))
    f_share = np.linalg.pinv(W_S) @ np.array([0.0, 0.0, PLATE_MASS * 9.81, 0.0, 0.0, 0.0])
    b = slice(6, 9)  # b's three force components, grasp axes
    share_b = np.asarray(scene.nominal.grasps.R_obj_grasp[1]) @ f_share[b]  # plate axes = world axes at home
    still = (np.asarray(rec.t) > 0.005) & (np.asarray(rec.t) < 0.045)
    assert share_b[2] > 0.2 * PLATE_MASS * 9.81  # a real share, not a token one
    np.testing.assert_allclose(f_w[still, 1], np.broadcast_to(share_b, (still.sum(), 3)), atol=SHARE_TOL)
    # Frictionless contact (c): force along the normal only, though the plate accelerates
    # along the contact plane; but for the slider's sliding inertia (its armature times its
    # acceleration relative to the plate, scenes/README.md). Measured on this run: 0.068 N
    # at the start-up transient's first tick, 3.2e-3 N from 20 ms until the move at 50 ms,
    # then up to 0.195 N while the plate accelerates at up to 3.84 m/s² (0.05 kg times that
    # is 0.192 N) and 0.07-0.09 N after it, the hand still sliding to its grasp point.
    n_w = np.asarray(scene.nominal.grasps.R_obj_grasp[2]) @ np.asarray(scene.nominal.grasps.normals[2])  # plate level
    push = f_w[:, 2] @ n_w
    tangential = np.linalg.norm(f_w[:, 2] - np.outer(push, n_w), axis=1)
    t = np.asarray(rec.t)
    z_cmd = np.asarray(rec.obj_pos_cmd[:, 2])
    a_max = np.abs(np.gradient(np.gradient(z_cmd, t), t)).max()
    assert tangential.max() < 1.5 * SLIDER_ARMATURE * a_max
    assert tangential[(t >= 0.02) & (t < 0.05)].max() < 6e-3


PUSH_RAMP_S = 0.1  # the push builds up over this (tri-frictionless-push's own: 0.2 s)
PUSH_TOL_N = 0.01  # measured: within 3.3e-3 N of 10/3 N from 0.15 s on, PI on or off


@pytest.mark.slow
@pytest.mark.parametrize("pi", [True, False], ids=["pi", "no_pi"])
def test_regression_frictionless_push_settles_at_two_thirds_of_its_command(pi):
    """Issue 17, solved by hand: the frictionless hand c is commanded to push with 5 N
    along its normal. The law acts on the command's null-space part. The three grasps sit
    at 120° on the rim and c's push passes through the centre, so the pseudo-inverse spreads
    a net 5 N inwards over the three force-carrying grasps equally: c keeps 2/3 of its
    push, 10/3 N, and the other two hold against it. The true push settles there and stays
    (before the slider's armature it swung between 0.1 and 7 N at 4–5 Hz, with the
    internal-force PI on and off alike); the recorded command is the 5 N push, and the
    internal-force metric, its error, is near zero while the true internal force is 10/3 N."""
    scene, task, out = _all_types_run("tri-frictionless-push", PUSH_RAMP_S, pi)
    gs = scene.nominal.grasps
    N = np.asarray(grasp.null_projector(grasp.grasp_matrix(gs), jnp.ones(gs.d)))
    f_d = np.asarray(task.f_int_d)
    np.testing.assert_array_equal(f_d[:-1], 0.0)
    assert f_d[-1] == 5.0
    assert N[-1, -1] == pytest.approx(2.0 / 3.0, abs=1e-12)
    rec = out.records
    assert not bool(out.diverged) and not bool(out.saturated)
    t = np.asarray(rec.t)
    n_o = np.asarray(gs.R_obj_grasp[2]) @ np.asarray(gs.normals[2])
    n_w = np.stack([np.asarray(se3.quat_to_rot(q)) for q in rec.obj_quat]) @ n_o  # (T, 3), actual pose
    along = lambda F: np.einsum("ti,ti->t", np.asarray(F)[:, 2, :3], n_w)  # noqa: E731
    push = along(rec.grasp_wrench_w)
    settled = t >= 1.5 * PUSH_RAMP_S
    assert np.abs(push[settled] - 10.0 / 3.0).max() < PUSH_TOL_N
    assert np.ptp(push[t >= 2 * PUSH_RAMP_S]) < PUSH_TOL_N
    np.testing.assert_allclose(along(rec.grasp_wrench_cmd_w)[settled], 5.0, atol=1e-9)
    true = np.asarray(metrics.internal_series(rec, gs, error=False))
    np.testing.assert_allclose(along(true)[settled], 10.0 / 3.0, atol=PUSH_TOL_N)
    err = np.abs(np.asarray(metrics.internal_series(rec, gs)))
    assert err[settled].max() < PUSH_TOL_N
    m = metrics.free_motion_metrics(rec, grasps=gs)
    assert bool(m["pass_int_force"]) and bool(m["pass_pos_err"])


@pytest.mark.slow
def test_regression_frictionless_hand_sliding_along_its_contact_is_no_divergence():
    """A frictionless hand may slide along the contact plane (in a 3 cm descent in 0.3 s it
    lags its grasp point by 8 mm, about the plate's peak speed over the null-space damping,
    and by more than the 10 mm of DIVERGED_GAP in heavier Monte Carlo worlds, which were
    then flagged as diverged): the divergence flag's grasp gap counts only its offset
    across the plane, along the normal; a rigid grasp's gap is the whole offset."""
    scene = load_scene("triple_frictionless")
    exp = paper.get("tri-frictionless-push")
    gains = paper.make_gains(exp, scene, dtype=jnp.float64)
    ctrl = controller.nominal_controller(scene, gains, paper.timing_for(exp), jnp.float64)
    task = paper.build_task(exp, scene, jnp.float64)
    d = plant.home_data(scene)
    s = plant.sense(scene, jnp.asarray(d.qpos), jnp.asarray(d.qvel), jnp.asarray(d.sensordata))
    cs = controller.init_controller_state(ctrl, task)
    c, a = scene.arms[2], scene.arms[0]
    R_g = d.site_xmat[c.grasp_site].reshape(3, 3)
    n_w = R_g @ np.asarray(scene.nominal.grasps.normals[2])
    t_w = np.cross(n_w, [0.0, 0.0, 1.0])

    def gap(arm, offset):
        xpos = d.site_xpos.copy()
        xpos[arm.ft_site] = xpos[arm.grasp_site] + offset
        rec = records.record(scene, task, cs, s, jnp.asarray(xpos), jnp.asarray(d.site_xmat), jnp.asarray(0.0))
        return float(rec.weld_gap), rec

    slid, rec = gap(c, 0.02 * t_w + 0.015 * np.array([0.0, 0.0, 1.0]) + 1e-4 * n_w)
    assert slid == pytest.approx(1e-4, abs=1e-12)
    assert not bool(records.diverged(jnp.asarray(d.qpos), jnp.asarray(d.qvel), rec))
    opened, rec = gap(c, 0.02 * n_w)
    assert opened == pytest.approx(0.02, abs=1e-12)
    assert bool(records.diverged(jnp.asarray(d.qpos), jnp.asarray(d.qvel), rec))
    assert gap(a, 0.02 * t_w)[0] == pytest.approx(0.02, abs=1e-12)


# tri-mixed, shortened (tests/shared.py), on MJX against the C engine, float64: a few
# times what they agree to (measured: plate position 5.3e-8 m, orientation 9.0e-8, joints
# 8.1e-7 rad, hand forces 3.8e-3 N and moments 2.9e-4 N m, torques 2.7e-3 N m): the
# point contacts (connect equalities) as well solved on MJX as the welds of fig4.
TRIPLE_AGREE = {"obj_pos": 2e-7, "obj_quat": 4e-7, "q": 3.5e-6, "force": 1.6e-2, "moment": 1.2e-3, "tau": 1.1e-2}


@pytest.mark.slow
@pytest.mark.xdist_group("triple_mixed")
def test_three_arms_on_mjx_and_the_c_engine_agree():
    import shared

    runs = [shared.run("tri-mixed", engine) for engine in ("mjx", "c")]
    a, b = (jax.tree_util.tree_map(np.asarray, r["rollout"].records) for r in runs)
    gaps = {
        "obj_pos": np.abs(a.obj_pos - b.obj_pos).max(), "obj_quat": np.abs(a.obj_quat - b.obj_quat).max(),
        "q": np.abs(a.q - b.q).max(), "force": np.abs(a.grasp_wrench_w[..., :3] - b.grasp_wrench_w[..., :3]).max(),
        "moment": np.abs(a.grasp_wrench_w[..., 3:] - b.grasp_wrench_w[..., 3:]).max(),
        "tau": np.abs(a.tau - b.tau).max(),
    }  # fmt: skip
    assert all(gaps[k] < TRIPLE_AGREE[k] for k in TRIPLE_AGREE), gaps
    assert a.obj_pos.shape[1:] == (3,) and a.q.shape[1:] == (3, 6)
    lag = np.abs(b.obj_pos - b.obj_pos_cmd).max()
    assert b.obj_pos[0, 2] - b.obj_pos[-1, 2] == pytest.approx(0.015, abs=2 * lag) and lag < 1e-3
    assert all(bool(r["metrics"]["pass"]) for r in runs)
