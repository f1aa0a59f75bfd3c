"""The internal-wrench split of :mod:`objimp_jax.metrics`: squeezing shows up as internal
force, load sharing does not; for rigid grasps the split of transmitted components is the
six-axis split; at non-rigid grasps it counts only what the grasps transmit."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import grasp, metrics, records, se3


def _world_wrenches(R_wg, S, f_S):
    """Hand wrenches (k, 6), world axes, from transmitted components in grasp axes."""
    F_g = (S @ f_S).reshape(-1, 6)
    return np.stack([np.concatenate([R @ F[:3], R @ F[3:]]) for R, F in zip(R_wg, F_g, strict=True)])


def _geometry(rng, k):
    p_o = rng.normal(size=3)
    R_wo = np.asarray(se3.so3_exp(jnp.asarray(rng.normal(size=3))))
    R_og = np.stack([np.asarray(se3.so3_exp(jnp.asarray(rng.normal(size=3)))) for _ in range(k)])
    p_og = rng.normal(size=(k, 3)) * 0.4
    return p_o, R_wo, R_og, p_og, p_o + p_og @ R_wo.T, np.einsum("ij,kjl->kil", R_wo, R_og)


def test_squeezing_is_internal_and_sharing_the_weight_is_not():
    p = np.array([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]])
    share = np.array([[0, 0, 4.9, 0, 0, 0], [0, 0, 4.9, 0, 0, 0]], float)
    np.testing.assert_allclose(metrics.internal_wrenches(jnp.asarray(p), jnp.asarray(share), jnp.zeros(3)), 0.0,
                               atol=1e-12)  # fmt: skip
    squeeze = share + np.array([[0, 3.0, 0, 0, 0, 0], [0, -3.0, 0, 0, 0, 0]])
    f_int = np.asarray(metrics.internal_wrenches(jnp.asarray(p), jnp.asarray(squeeze), jnp.zeros(3)))
    np.testing.assert_allclose(f_int[:, 1], [3.0, -3.0], atol=1e-12)
    np.testing.assert_allclose(np.delete(f_int, 1, axis=1), 0.0, atol=1e-12)


def test_transmitted_split_is_the_six_axis_split_for_rigid_grasps():
    rng = np.random.default_rng(3)
    p_o, _, _, _, p_w, R_wg = _geometry(rng, 3)
    F = rng.normal(size=(3, 6))
    S = np.eye(18)
    a = metrics.internal_wrenches(jnp.asarray(p_w), jnp.asarray(F), jnp.asarray(p_o))
    b = metrics.internal_wrenches_transmitted(jnp.asarray(p_w), jnp.asarray(F), jnp.asarray(p_o), jnp.asarray(R_wg), S)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-10)
    assert np.abs(np.asarray(a)).max() > 0.1  # random wrenches do squeeze


def test_transmitted_split_at_point_and_frictionless_grasps():
    """A minimum-norm distribution of a net wrench over the transmitted components has no
    internal part, though the six-axis split finds one; adding a null-space vector of
    ``W_S`` gives exactly that vector back."""
    rng = np.random.default_rng(4)
    p_o, _, R_og, p_og, p_w, R_wg = _geometry(rng, 3)
    gs = grasp.make_grasp_set(("rigid", "point", "frictionless"), R_og, p_og, normals=(None, None, (0.0, 0.0, 1.0)))
    S = gs.S
    # W_S at the actual pose, world axes about the COM
    blocks = []
    for i in range(3):
        T = np.kron(np.eye(2), R_wg[i])
        W_i = np.block([[np.eye(3), np.zeros((3, 3))], [np.asarray(se3.hat(jnp.asarray(p_w[i] - p_o))), np.eye(3)]])
        blocks.append(W_i @ T)
    W_S = np.concatenate(blocks, axis=1) @ S
    f_min = np.linalg.pinv(W_S) @ rng.normal(size=6)
    args = (jnp.asarray(p_w), None, jnp.asarray(p_o), jnp.asarray(R_wg), S)

    def split(f_S):
        F = jnp.asarray(_world_wrenches(R_wg, S, f_S))
        return np.asarray(metrics.internal_wrenches_transmitted(args[0], F, *args[2:])), F

    got, F = split(f_min)
    np.testing.assert_allclose(got, 0.0, atol=1e-10)
    assert np.abs(np.asarray(metrics.internal_wrenches(args[0], F, args[2]))).max() > 1e-3
    null = np.linalg.svd(W_S)[2][6:].T  # (d, d - 6) basis of W_S's null space
    n = null @ rng.normal(size=null.shape[1])
    got, _ = split(f_min + n)
    np.testing.assert_allclose(got, _world_wrenches(R_wg, S, n), atol=1e-10)
    # nothing is reported in a direction a grasp cannot push in
    frictionless = got[2, :3] @ R_wg[2]  # grasp axes
    np.testing.assert_allclose(frictionless[:2], 0.0, atol=1e-10)
    np.testing.assert_allclose(got[1:, 3:], 0.0, atol=1e-10)


def _record(p_o, R_wo, p_w, F_true, F_cmd):
    """A one-sample record (T = 1) of hands at ``p_w`` with true wrenches ``F_true`` and
    commanded ones ``F_cmd`` (k, 6), world axes; the fields the metrics do not read are zero."""
    k = p_w.shape[0]
    one = lambda x: jnp.asarray(x)[None]  # noqa: E731
    z = lambda *s: jnp.zeros((1, *s))  # noqa: E731
    quat = se3.rot_to_quat(jnp.asarray(R_wo))
    return records.Record(
        t=z(), obj_pos=one(p_o), obj_quat=one(quat), obj_pos_cmd=one(p_o), obj_quat_cmd=one(quat),
        grasp_pos_w=one(p_w), grasp_wrench_w=one(F_true), grasp_wrench_cmd_w=one(F_cmd), env_wrench_w=z(6),
        scale=z(), q=z(k, 6), tau=z(k, 6), f_ext_hat_w=z(6), weld_gap=z(), in_contact=jnp.zeros(1, bool),
        self_motion=z(k, 2),
    )  # fmt: skip


def _world_grasp_matrix(p_o, p_w, R_wg, S):
    """``W_S`` (6, d) at the actual pose: transmitted components -> net wrench at the COM, world axes."""
    blocks = []
    for i in range(p_w.shape[0]):
        W_i = np.block([[np.eye(3), np.zeros((3, 3))], [np.asarray(se3.hat(jnp.asarray(p_w[i] - p_o))), np.eye(3)]])
        blocks.append(W_i @ np.kron(np.eye(2), R_wg[i]))
    return np.concatenate(blocks, axis=1) @ S


@pytest.mark.slow
def test_internal_force_metric_is_the_error_from_the_commanded_one_for_every_grasp_type():
    """Hands that carry a load and squeeze exactly as commanded have no internal-force
    error (their internal part is the command's null-space part, which the metric reads
    back); hands that carry the load and do not squeeze err by minus that part. Whatever
    the commanded components outside the null space: only its projection is a command.
    Rigid grasps (the six-axis split) and mixed ones (the transmitted split) alike."""
    rng = np.random.default_rng(17)
    mixed = (("rigid", "point", "frictionless"), (None, None, (0.0, 0.0, 1.0)))
    for kinds, normals in ((("rigid",) * 3, None), mixed):
        p_o, R_wo, R_og, p_og, p_w, R_wg = _geometry(rng, 3)
        gs = grasp.make_grasp_set(kinds, R_og, p_og, normals)
        S = gs.S
        W_S = _world_grasp_matrix(p_o, p_w, R_wg, S)
        N = np.eye(gs.d) - np.linalg.pinv(W_S) @ W_S
        f_load = np.linalg.pinv(W_S) @ rng.normal(size=6)
        f_cmd = 3.0 * rng.normal(size=gs.d)
        F_cmd = _world_wrenches(R_wg, S, f_cmd)
        squeezed = _record(p_o, R_wo, p_w, _world_wrenches(R_wg, S, f_load + N @ f_cmd), F_cmd)
        np.testing.assert_allclose(np.asarray(metrics.internal_series(squeezed, gs)), 0.0, atol=1e-9)
        want = _world_wrenches(R_wg, S, N @ f_cmd)[None]
        assert np.abs(want).max() > 0.5  # a real squeeze
        np.testing.assert_allclose(np.asarray(metrics.internal_series(squeezed, gs, error=False)), want, atol=1e-9)
        np.testing.assert_allclose(np.asarray(metrics.commanded_internal_series(squeezed, gs)), want, atol=1e-9)
        m = metrics.free_motion_metrics(squeezed, grasps=gs)
        assert float(np.max(m["int_force_max_N"])) < 1e-9 and bool(m["pass_int_force"])
        loose = _record(p_o, R_wo, p_w, _world_wrenches(R_wg, S, f_load), F_cmd)
        np.testing.assert_allclose(np.asarray(metrics.internal_series(loose, gs)), -want, atol=1e-9)
        m = metrics.free_motion_metrics(loose, grasps=gs)
        np.testing.assert_allclose(np.asarray(m["int_force_max_N"]), np.abs(want[0, :, :3]).max(axis=0), atol=1e-9)


def test_metrics_without_a_commanded_internal_force_are_the_true_wrenches_split():
    """Where no internal force is commanded (every experiment but tri-frictionless-push:
    ``f_int_d = 0``, so the recorded commanded wrenches are zero), the metrics are the
    split of the true wrenches, bit for bit, as before the command was recorded."""
    rng = np.random.default_rng(18)
    p_o, R_wo, R_og, p_og, p_w, _ = _geometry(rng, 2)
    F = rng.normal(size=(2, 6))
    rec = _record(p_o, R_wo, p_w, F, np.zeros((2, 6)))
    # the series as computed before the command was recorded
    old = np.asarray(jax.vmap(metrics.internal_wrenches)(rec.grasp_pos_w, rec.grasp_wrench_w, rec.obj_pos))
    assert np.abs(old).max() > 0.1
    gs = grasp.make_grasp_set(("rigid", "rigid"), R_og, p_og)
    for g in (None, gs):
        np.testing.assert_array_equal(np.abs(np.asarray(metrics.internal_series(rec, g))), np.abs(old))
        m = metrics.free_motion_metrics(rec, grasps=g)
        np.testing.assert_array_equal(np.asarray(m["int_force_max_N"]), np.abs(old[0, :, :3]).max(axis=0))
        np.testing.assert_array_equal(np.asarray(m["int_moment_max_Nm"]), np.abs(old[0, :, 3:]).max(axis=0))


# ------------------------------------------------------------------ bounds on hand-built series

H = 0.01  # s between records of the hand-built series


def _series_record(t, scale=None, force=None, squeeze=None, obj_pos=None, obj_pos_cmd=None, quat=None, quat_cmd=None):
    """A two-hand :class:`~objimp_jax.records.Record` of a bar held at (0, ±0.5, 0) about its
    centre: each hand carries half of 5 N up, plus ``squeeze`` (T,) N along Y (internal);
    ``force`` (T,) the environment's vertical force, ``scale`` (T,) the scale's reading."""
    n = len(t)
    z = lambda *s: np.zeros((n, *s))  # noqa: E731
    sq = np.zeros(n) if squeeze is None else np.asarray(squeeze)
    F = z(2, 6)
    F[:, :, 2] = 2.5
    F[:, 0, 1], F[:, 1, 1] = sq, -sq
    env = z(6)
    if force is not None:
        env[:, 2] = force
    unit = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return records.Record(
        t=jnp.asarray(t), obj_pos=jnp.asarray(z(3) if obj_pos is None else obj_pos),
        obj_quat=jnp.asarray(unit if quat is None else quat),
        obj_pos_cmd=jnp.asarray(z(3) if obj_pos_cmd is None else obj_pos_cmd),
        obj_quat_cmd=jnp.asarray(unit if quat_cmd is None else quat_cmd),
        grasp_pos_w=jnp.asarray(np.broadcast_to([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]], (n, 2, 3))),
        grasp_wrench_w=jnp.asarray(F), grasp_wrench_cmd_w=jnp.asarray(z(2, 6)), env_wrench_w=jnp.asarray(env),
        scale=jnp.asarray(np.zeros(n) if scale is None else scale), q=jnp.asarray(z(2, 6)), tau=jnp.asarray(z(2, 6)),
        f_ext_hat_w=jnp.asarray(z(6)), weld_gap=jnp.asarray(np.zeros(n)), in_contact=jnp.asarray(np.zeros(n, bool)),
        self_motion=jnp.asarray(np.zeros((n, 2, 2))),
    )  # fmt: skip


def _contact_series(n=400):
    """First physical contact at record 81 (t = 0.81 s: the scale reads 0.2 N, not above the
    0.2 N threshold, at 0.80 s); the force window opens 1 s later (record 181)."""
    t = np.arange(n) * H
    scale = np.zeros(n)
    scale[80], scale[81:] = metrics.CONTACT_THRESHOLD, 6.0
    force = np.zeros(n)
    force[81:] = 6.0  # still building up: outside the window
    force[179] = 30.0  # a spike 0.02 s before the window: not counted
    i = np.arange(181, n)
    force[181:] = 10.0 + 0.3 * np.sin(0.7 * i)  # within the window: error up to 0.3 N ...
    force[250] = 10.42  # ... and one sample 0.42 N off
    squeeze = np.zeros(n)
    squeeze[100:170] = 3.0  # internal force before the window: counted (the whole run's bound)
    squeeze[300] = -0.4  # in the window
    return t, scale, force, squeeze


def test_contact_metrics_on_a_hand_built_series():
    t, scale, force, squeeze = _contact_series()
    m = {k: np.asarray(v) for k, v in metrics.contact_metrics(_series_record(t, scale, force, squeeze)).items()}
    assert m["t_first_contact_s"] == pytest.approx(0.81, abs=1e-12)
    assert m["contact_force_err_max_N"] == pytest.approx(0.42, abs=1e-12)
    window = slice(181, None)
    assert m["contact_force_mean_N"] == pytest.approx(force[window].mean(), abs=1e-12)
    # The internal force over the whole run (the 3 N squeeze before the window counts); the
    # settled window's peak apart.
    np.testing.assert_allclose(m["int_force_max_N"], [0.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m["int_force_settled_max_N"], [0.0, 0.4, 0.0], atol=1e-12)
    assert m["held_after_contact_s"] == pytest.approx(t[-1] - 0.81, abs=1e-12)
    assert m["pass_contact_force"] and m["pass_hold"] and not m["pass_int_force"]
    # The force is a magnitude: the same series pushing the other way reads the same.
    m_neg = metrics.contact_metrics(_series_record(t, scale, -force, squeeze))
    assert float(m_neg["contact_force_err_max_N"]) == pytest.approx(0.42, abs=1e-12)


def test_contact_metrics_fail_where_each_bound_is_missed():
    t, scale, force, squeeze = _contact_series()
    off = force.copy()
    off[260] = 10.0 - 0.51  # 0.51 N low, in the window
    m = metrics.contact_metrics(_series_record(t, scale, off, squeeze))
    assert float(m["contact_force_err_max_N"]) == pytest.approx(0.51, abs=1e-12) and not bool(m["pass_contact_force"])
    sq = np.where(squeeze > 1.0, 0.0, squeeze)  # without the squeeze before the window
    m = metrics.contact_metrics(_series_record(t, scale, force, sq))
    assert bool(m["pass_int_force"])
    sq[390] = 1.2
    m = metrics.contact_metrics(_series_record(t, scale, force, sq))
    assert float(m["int_force_max_N"][1]) == pytest.approx(1.2, abs=1e-12) and not bool(m["pass_int_force"])
    short = slice(0, 280)  # ends 1.98 s after first contact: not held the 2 s
    m = metrics.contact_metrics(_series_record(t[short], scale[short], force[short], squeeze[short]))
    assert float(m["held_after_contact_s"]) == pytest.approx(1.98, abs=1e-12) and not bool(m["pass_hold"])
    assert bool(m["pass_contact_force"]) and not bool(m["pass_int_force"])  # the 3 N squeeze
    # Never touching: no contact time, every contact bound fails.
    m = metrics.contact_metrics(_series_record(t, np.full(len(t), 0.2), force, squeeze))
    assert np.isinf(float(m["t_first_contact_s"]))
    assert not any(bool(m[k]) for k in ("pass_contact_force", "pass_int_force", "pass_hold"))


def test_free_motion_metrics_read_position_and_orientation_errors():
    """Per-axis peak position error and the peak angle between measured and commanded
    orientations (an error of known angle about a random axis), from ``start`` on."""
    rng = np.random.default_rng(5)
    n = 50
    t = np.arange(n) * H
    cmd = rng.normal(size=(n, 3))
    err = rng.normal(size=(n, 3)) * 1e-4
    err[3] = [5e-3, 0.0, 0.0]  # early and large, excluded with start = 0.1 s
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angles = np.linspace(0.0, 0.3, n)
    angles[3] = 1.0
    R_cmd = np.asarray(jax.vmap(se3.so3_exp)(jnp.asarray(rng.normal(size=(n, 3)))))
    R = R_cmd @ np.asarray(jax.vmap(se3.so3_exp)(jnp.asarray(angles[:, None] * axis)))
    q = lambda Rs: np.asarray(jax.vmap(se3.rot_to_quat)(jnp.asarray(Rs)))  # noqa: E731
    rec = _series_record(t, obj_pos=cmd + err, obj_pos_cmd=cmd, quat=q(R), quat_cmd=q(R_cmd))
    np.testing.assert_allclose(np.asarray(metrics.orientation_error_series(rec)), angles, atol=1e-9)
    m = metrics.free_motion_metrics(rec, start=0.1)
    np.testing.assert_allclose(np.asarray(m["pos_err_max_m"]), np.abs(err[10:]).max(axis=0), rtol=1e-9)
    assert float(m["rot_err_max_rad"]) == pytest.approx(0.3, abs=1e-9)
    assert bool(m["pass_pos_err"])
    m_all = metrics.free_motion_metrics(rec)
    assert float(m_all["pos_err_max_m"][0]) == pytest.approx(5e-3) and not bool(m_all["pass_pos_err"])
    assert float(m_all["rot_err_max_rad"]) == pytest.approx(1.0, abs=1e-9)


def _contact_record(t, squeeze_y, press):
    """A bar held by two hands at y = ±0.5 m, pressing on a scale with ``press`` (T,) N and
    squeezed along Y by ``squeeze_y`` (T,) N, sampled at ``t`` (T,)."""
    T = len(t)
    p_o = jnp.zeros((T, 3))
    p_w = jnp.broadcast_to(jnp.asarray([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]]), (T, 2, 3))
    F = np.zeros((T, 2, 6))
    F[:, 0, 1], F[:, 1, 1] = squeeze_y, -squeeze_y  # equal and opposite: a pure squeeze
    F[:, :, 2] = 0.5 * (4.9 - np.asarray(press))[:, None]  # the weight less the scale's push, shared
    env = np.zeros((T, 6))
    env[:, 2] = press
    quat = jnp.broadcast_to(jnp.asarray([1.0, 0.0, 0.0, 0.0]), (T, 4))
    z = lambda *s: jnp.zeros((T, *s))  # noqa: E731
    return records.Record(
        t=jnp.asarray(t), obj_pos=p_o, obj_quat=quat, obj_pos_cmd=p_o, obj_quat_cmd=quat, grasp_pos_w=p_w,
        grasp_wrench_w=jnp.asarray(F), grasp_wrench_cmd_w=z(2, 6), env_wrench_w=jnp.asarray(env),
        scale=jnp.asarray(press), q=z(2, 6), tau=z(2, 6), f_ext_hat_w=z(6), weld_gap=z(), in_contact=z() > 0,
        self_motion=z(2, 2),
    )  # fmt: skip


def test_contact_internal_force_counts_the_whole_run_the_impact_included():
    """fig5's internal force is bounded over the whole run (the paper: as in experiment 1):
    a 2 N squeeze for a few milliseconds at the impact fails the bound although the settled
    window (from 1 s after contact) is quiet; that window's peak stays a second metric."""
    t = np.arange(0.0, 6.0, 0.001)
    press = np.where(t >= 2.4, 10.0, 0.0)
    squeeze = np.where((t >= 2.4) & (t < 2.405), 2.1, 0.003)
    m = metrics.contact_metrics(_contact_record(t, squeeze, press))
    assert np.isclose(float(m["t_first_contact_s"]), 2.4)
    np.testing.assert_allclose(np.asarray(m["int_force_max_N"])[1], 2.1, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(m["int_force_settled_max_N"])[1], 0.003, rtol=1e-9)
    assert not bool(m["pass_int_force"]) and bool(m["pass_contact_force"]) and bool(m["pass_hold"])
    quiet = metrics.contact_metrics(_contact_record(t, np.full_like(t, 0.003), press))
    assert bool(quiet["pass_int_force"])
    settled = np.asarray(m["int_force_settled_max_N"])
    np.testing.assert_array_equal(np.asarray(quiet["int_force_settled_max_N"]), settled)


def test_the_grasp_line_metric_reads_the_squeeze_along_the_line_joining_the_grasps():
    """Two hands squeezing a bar along the line joining them: the metric reads the squeeze
    whichever world axis that line lies along (world Y as on the PUMA bar, world X as on
    ALOHA's, or a turned one); ``int_force_y_max_N`` reads world Y only. With three hands
    the line runs from the object's centre to each grasp."""
    for u in ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.6, 0.8, 0.0)):
        u = np.asarray(u)
        p_w = np.stack([-0.3 * u, 0.3 * u]) + np.array([0.0, 0.5, 0.2])
        p_o = p_w.mean(axis=0)
        share = np.tile([0.0, 0.0, 1.96, 0.0, 0.0, 0.0], (2, 1))
        F = share + np.concatenate([np.stack([-2.0 * u, 2.0 * u]), np.zeros((2, 3))], axis=1)  # pulled apart, 2 N
        m = metrics.free_motion_metrics(_record(p_o, np.eye(3), p_w, F, np.zeros((2, 6))))
        np.testing.assert_allclose(float(m["int_force_grasp_line_max_N"]), 2.0, atol=1e-9)
        np.testing.assert_allclose(float(m["int_force_y_max_N"]), 2.0 * abs(u[1]), atol=1e-9)
    p_w = np.array([[0.3, 0.0, 0.0], [-0.15, 0.26, 0.0], [-0.15, -0.26, 0.0]])
    axes = np.asarray(metrics.grasp_line_axes(jnp.asarray(p_w), jnp.zeros(3)))
    np.testing.assert_allclose(axes, p_w / np.linalg.norm(p_w, axis=1, keepdims=True), atol=1e-12)


def test_an_experiments_bounds_set_its_pass_flags():
    """The same records pass or fail by the bounds they are held to: a 5 N press read
    against the paper's 10 N command fails, against its own 5 ± 0.25 N passes; a tighter
    internal-force bound fails a squeeze the paper's bound passes."""
    p_w = np.array([[-0.169, 0.5, 0.2], [0.169, 0.5, 0.2]])
    p_o = p_w.mean(axis=0)
    T = 400
    t = np.arange(T) * 0.01
    F = np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (2, 1))
    F[0, 0], F[1, 0] = -0.5, 0.5  # 0.5 N of squeeze along X
    rec = _record(p_o, np.eye(3), p_w, F, np.zeros((2, 6)))
    rec = jax.tree_util.tree_map(lambda x: jnp.repeat(x, T, axis=0), rec)
    press = np.where(t >= 0.5, 5.1, 0.0)
    rec = rec.replace(t=jnp.asarray(t), scale=jnp.asarray(press),
                      env_wrench_w=jnp.zeros((T, 6)).at[:, 2].set(jnp.asarray(press)))  # fmt: skip
    paper = metrics.contact_metrics(rec)
    assert not bool(paper["pass_contact_force"]) and bool(paper["pass_int_force"])
    aloha = dataclasses.replace(metrics.PAPER_BOUNDS, force_cmd=5.0, force_tol=0.25)
    own = metrics.contact_metrics(rec, bounds=aloha)
    assert bool(own["pass_contact_force"]) and bool(own["pass_hold"])
    np.testing.assert_allclose(float(own["contact_force_err_max_N"]), 0.1, atol=1e-12)
    tight = metrics.free_motion_metrics(rec, bounds=dataclasses.replace(metrics.PAPER_BOUNDS, int_force=0.4))
    assert not bool(tight["pass_int_force"]) and bool(metrics.free_motion_metrics(rec)["pass_int_force"])


def _redundant_rollout(speed, posture, n_joints=7):
    """A still, unloaded two-hand record (T = len(speed)) whose arms have ``n_joints`` joints
    and whose first arm's recorded self-motion is ``speed`` (T,) rad/s and ``posture`` (T,)
    rad (the second arm's half of them), as a :class:`~objimp_jax.records.Rollout`."""
    p_w = np.array([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]])
    T = len(speed)
    rec = _record(np.zeros(3), np.eye(3), p_w, np.zeros((2, 6)), np.zeros((2, 6)))
    rec = jax.tree_util.tree_map(lambda x: jnp.repeat(x, T, axis=0), rec)
    own = np.stack([speed, posture], axis=-1)  # (T, 2)
    rec = rec.replace(
        t=jnp.asarray(np.arange(T) * H), q=jnp.zeros((T, 2, n_joints)), tau=jnp.zeros((T, 2, n_joints)),
        self_motion=jnp.asarray(np.stack([own, 0.5 * own], axis=1)),
    )  # fmt: skip
    no = jnp.asarray(False)
    return records.Rollout(records=rec, diverged=no, near_singular=no, saturated=no)


def test_the_self_motion_metrics_and_their_bound():
    """Arms of 7 joints add the peak self-motion speed and posture error over time and arms;
    where the bounds judge them (the Panda experiments' 0.1 rad/s and 0.1 rad) a peak over
    either bound fails ``pass_self_motion`` and ``pass`` while every other bound holds; the
    paper's bounds report them and judge nothing; 6-joint arms have no such metrics."""
    import dataclasses as dc

    t = np.arange(50) * H
    speed, posture = 0.05 * np.sin(np.pi * t / t[-1]), 0.02 * t
    panda = dc.replace(metrics.PAPER_BOUNDS, self_motion_speed=0.1, posture_err=0.1)
    ok = metrics.rollout_metrics("free", _redundant_rollout(speed, posture), bounds=panda)
    np.testing.assert_allclose(float(ok["self_motion_speed_max_rad_s"]), speed.max(), rtol=1e-12)
    np.testing.assert_allclose(float(ok["posture_err_max_rad"]), posture.max(), rtol=1e-12)
    assert bool(ok["pass_self_motion"]) and bool(ok["pass"])
    for s, p in ((speed * 3.0, posture), (speed, posture * 12.0)):  # 0.15 rad/s; 0.118 rad
        for kind in ("free", "contact"):
            bad = metrics.rollout_metrics(kind, _redundant_rollout(s, p), bounds=panda)
            assert not bool(bad["pass_self_motion"]) and not bool(bad["pass"]), kind
    free = metrics.rollout_metrics("free", _redundant_rollout(speed * 3.0, posture))
    assert "pass_self_motion" not in free and bool(free["pass"]) and "posture_err_max_rad" in free
    six = metrics.rollout_metrics("free", _redundant_rollout(speed, posture, n_joints=6), bounds=panda)
    assert not any("self_motion" in k or "posture" in k for k in six)


def test_the_tuning_objective_holds_the_self_motion_to_its_bound():
    """The margin objective gains a ``self_motion`` bound where the bounds judge it: its
    terms are the recorded speed and posture error over their bounds (every tick, every
    arm), its shortfall is small (softplus tails) for a self-motion well inside them and about its excess
    beyond ``1 − μ`` outside; the component count follows (``n_components``)."""
    import dataclasses as dc

    from objimp_jax.tuning import objective

    t = np.arange(50) * H
    speed, posture = 0.05 * np.sin(np.pi * t / t[-1]), 0.02 * t
    panda = dc.replace(metrics.PAPER_BOUNDS, self_motion_speed=0.1, posture_err=0.1)
    assert objective.bound_names("free", panda) == ("pos_err", "int_force", "int_moment", "self_motion")
    assert objective.bound_names("contact") == ("contact_force", "int_force")
    out = _redundant_rollout(speed, posture)
    terms = objective.bound_terms("free", out.records, panda)["self_motion"]
    sm = np.asarray(out.records.self_motion)
    np.testing.assert_allclose(np.asarray(terms), np.concatenate([sm[..., 0].ravel() / 0.1, sm[..., 1].ravel() / 0.1]))
    spec = objective.ObjectiveSpec(kind="free", form="margin", bounds=panda)
    inside, _ = objective.world_components(spec, out)
    outside, parts = objective.world_components(spec, _redundant_rollout(speed, posture * 40.0))  # 0.39 rad
    assert inside.shape == outside.shape == (objective.n_components(spec),)
    assert float(inside[3]) < 0.01
    assert float(outside[3]) == pytest.approx(float(parts["bound_peaks"][3]) - 0.7, abs=0.01)
    assert float(parts["bound_peaks"][3]) == pytest.approx(0.392 / 0.1, rel=0.01)
