"""ContactTask (experiment 2's detection rule) on hand-built force series: the threshold
along the pressing direction, arming after ``detect_after``, the latch of the contact
state and of the environment's position, the commands after contact and the force ramp.

The task runs as the object module runs it, once per cycle in a ``lax.scan`` over a
series of observations, with its state carried from cycle to cycle."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import se3
from objimp_jax.commands import PoseProfile, pose_twist_accel, quintic
from objimp_jax.tasks import ContactTask, TaskObservation

DT = 0.0022  # s, the object module's period
THRESHOLD, ARMED_AT, FORCE, RAMP = 2.0, 0.1, 10.0, 0.05
R_CONTACT = np.array([0.0, 0.0, -0.015])  # C below the centre of mass, object frame
PRESS = np.array([0.0, 0.0, 1.0])  # the environment pushes the object up


def _task(**changes) -> ContactTask:
    f = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    profile = PoseProfile(
        R0=f(np.eye(3)), p0=f([0.1, 0.0, 0.7]), dp=f([0.0, 0.0, -0.15]), axis=f([0.0, 0.0, 1.0]), angle=f(0.2),
        pivot=f([0.1, 0.0, 0.7]), t0=f(0.0), duration=f(0.5),
    )  # fmt: skip
    kw = dict(
        profile=profile, r_contact=f(R_CONTACT), press_dir=f(PRESS), force=f(FORCE), detect_force=f(THRESHOLD),
        detect_after=f(ARMED_AT), ramp=f(RAMP), f_int_d=f(np.zeros(12)), f_int_ramp=f(0.0),
    )  # fmt: skip
    return ContactTask(**{**kw, **{k: f(v) for k, v in changes.items()}})


def _observations(n: int, force_up: np.ndarray, lateral: float = 0.0):
    """A measured object that follows a path of its own (so the latch can be told from it)
    and the estimated external force: ``force_up`` (n,) along +Z and ``lateral`` along X."""
    t = np.arange(n) * DT
    p = np.stack([0.1 + 0.01 * t, 0.002 * np.sin(20 * t), 0.7 - 0.2 * t], axis=1)
    R = np.stack([np.asarray(se3.so3_exp(jnp.asarray([0.0, 0.0, 0.3 * x]))) for x in t])
    F = np.zeros((n, 6))
    F[:, 2], F[:, 0] = force_up, lateral
    return t, TaskObservation(R_world_obj=jnp.asarray(R), p_world_obj=jnp.asarray(p), F_ext_world=jnp.asarray(F))


def _run(task: ContactTask, t: np.ndarray, obs: TaskObservation):
    """Every cycle's command and state after it (leading axis n)."""

    def cycle(state, x):
        ti, o = x
        cmd, state = task.command(state, ti, o)
        return state, (cmd, state)

    _, (cmds, states) = jax.jit(lambda: jax.lax.scan(cycle, task.init_state(), (jnp.asarray(t), obs)))()
    return jax.tree_util.tree_map(np.asarray, cmds), jax.tree_util.tree_map(np.asarray, states)


def test_detection_is_the_first_armed_cycle_above_the_threshold_and_it_latches():
    n = 200
    t = np.arange(n) * DT
    # A spike before arming (ignored), a dip just at the threshold (not above it), then a
    # crossing at cycle 80; afterwards the force falls back to zero (the latch holds).
    force = np.zeros(n)
    force[10:20] = 50.0  # t < 0.1 s: the start-up transient of the estimate
    force[60:70] = THRESHOLD  # equal is not above
    force[80:120] = THRESHOLD + 1e-6
    t, obs = _observations(n, force)
    _, st = _run(_task(), t, obs)
    first = 80
    assert t[first - 1] >= ARMED_AT  # the crossing is armed, the spike was not
    np.testing.assert_array_equal(st.in_contact, np.arange(n) >= first)
    np.testing.assert_array_equal(st.t_contact[:first], np.inf)
    np.testing.assert_array_equal(st.t_contact[first:], t[first])
    # The environment's position: C measured at the detection cycle, held afterwards.
    p_c = np.asarray(obs.p_world_obj[first]) + np.asarray(obs.R_world_obj[first]) @ R_CONTACT
    np.testing.assert_allclose(st.p_latch[first:], np.broadcast_to(p_c, (n - first, 3)), rtol=0, atol=1e-15)
    R_d = np.asarray(_task().profile(jnp.asarray(t[first]))[0])
    np.testing.assert_allclose(st.R_latch[first:], np.broadcast_to(R_d, (n - first, 3, 3)), rtol=0, atol=1e-15)


def test_force_across_or_against_the_pressing_direction_is_no_contact():
    n = 120
    t, obs = _observations(n, np.full(n, -50.0), lateral=50.0)  # pulled down, pushed sideways
    _, st = _run(_task(), t, obs)
    assert not st.in_contact.any()
    # ... and the same series with the pressing direction along X is one.
    _, st_x = _run(_task(press_dir=[1.0, 0.0, 0.0]), t, obs)
    assert st_x.in_contact[-1] and t[np.argmax(st_x.in_contact)] == pytest.approx(t[t >= ARMED_AT][0])


def test_commands_before_and_after_contact():
    n, first = 150, 90
    force = np.where(np.arange(n) >= first, 5.0, 0.0)
    t, obs = _observations(n, force)
    task = _task()
    cmds, st = _run(task, t, obs)
    assert st.in_contact[first] and not st.in_contact[first - 1]
    # Before: the profile of the centre of mass, no force, C at the centre of mass.
    for i in (0, first - 1):
        R, p, V, A = (np.asarray(x) for x in pose_twist_accel(task.profile, jnp.asarray(t[i])))
        np.testing.assert_allclose(cmds.R_d[i], R, atol=1e-15)
        np.testing.assert_allclose(cmds.p_d[i], p, atol=1e-15)
        np.testing.assert_allclose(cmds.V_d[i], V, atol=1e-12)
        np.testing.assert_allclose(cmds.A_d[i], A, atol=1e-9)
        np.testing.assert_array_equal(cmds.F_d[i], 0.0)
        np.testing.assert_array_equal(cmds.r_obj_contact[i], 0.0)
    assert np.abs(cmds.V_d[: first - 1]).max() > 0.1  # the profile does move
    # After: C held where it was found across the pressing direction, following the
    # environment along it; no motion commanded; the orientation latched; C the target.
    after = np.arange(first, n)
    p_c_now = np.asarray(obs.p_world_obj)[after] + np.einsum("nij,j->ni", np.asarray(obs.R_world_obj)[after], R_CONTACT)
    p_latch = st.p_latch[first]
    want = p_latch + np.outer((p_c_now - p_latch) @ PRESS, PRESS)
    np.testing.assert_allclose(cmds.p_d[after], want, rtol=0, atol=1e-15)
    assert np.abs(cmds.p_d[after, 2] - p_latch[2]).max() > 1e-3  # it does follow along Z ...
    np.testing.assert_allclose(cmds.p_d[after, :2], np.broadcast_to(p_latch[:2], (len(after), 2)), atol=1e-15)
    np.testing.assert_array_equal(cmds.V_d[after], 0.0)
    np.testing.assert_array_equal(cmds.A_d[after], 0.0)
    np.testing.assert_array_equal(cmds.R_d[after], np.broadcast_to(st.R_latch[first], (len(after), 3, 3)))
    np.testing.assert_array_equal(cmds.r_obj_contact[after], np.broadcast_to(R_CONTACT, (len(after), 3)))
    # The commanded force ramps from 0 to FORCE along the pressing direction over RAMP s
    # (quintic), then stays; no moment.
    s = np.asarray(quintic(jnp.asarray((t[after] - t[first]) / RAMP)))
    np.testing.assert_allclose(cmds.F_d[after, :3], np.outer(s * FORCE, PRESS), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cmds.F_d[:, 3:], 0.0)
    assert cmds.F_d[first, 2] == 0.0 and cmds.F_d[-1, 2] == FORCE
    half = first + round(RAMP / 2 / DT)
    assert cmds.F_d[half, 2] == pytest.approx(FORCE * float(quintic(jnp.asarray((t[half] - t[first]) / RAMP))))
    assert 0.3 * FORCE < cmds.F_d[half, 2] < 0.7 * FORCE
    np.testing.assert_array_equal(np.diff(cmds.F_d[after, 2]) >= 0, True)


def test_the_shipped_fig5_task_detects_with_its_own_settings():
    """fig5's numbers reach the task: threshold 2 N, armed at the start of the approach,
    10 N commanded with a 0.5 s ramp."""
    from objimp_jax.experiments import paper
    from objimp_jax.plant import load_scene

    exp = paper.get("fig5")
    task = paper.build_task(exp, load_scene(exp.scene), jnp.float64)
    assert (float(task.detect_force), float(task.detect_after), float(task.force), float(task.ramp)) == (
        2.0, exp.move["t0"], 10.0, 0.5,
    )  # fmt: skip
    np.testing.assert_array_equal(np.asarray(task.press_dir), PRESS)
    assert float(task.r_contact[2]) < 0.0 and float(task.r_contact[0]) == float(task.r_contact[1]) == 0.0


# --------------------------------------------------------------------------- closed loop

# fig5, shortened (tests/shared.py), on MJX against the C engine, float64: a few times
# what they agree to over the whole run (measured: object position 5.4e-7 m, orientation
# 8.2e-8, joints 1.8e-6 rad, hand forces 0.028 N and moments 2.8e-3 N m, torques 0.11 N m,
# the scale's reading 0.039 N; the largest at the impact on the pan, where the two
# engines' contact solvers differ most). Both detect the contact at the same tick.
CONTACT_AGREE = {
    "obj_pos": 2e-6, "obj_quat": 3e-7, "q": 7.5e-6, "force": 0.12, "moment": 0.012, "tau": 0.45, "scale": 0.16,
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.xdist_group("dual_bar_scale")
def test_fig5_on_mjx_and_the_c_engine_agree_through_the_contact():
    import shared

    from objimp_jax import metrics

    runs = [shared.run("fig5", engine) for engine in ("mjx", "c")]
    a, b = (jax.tree_util.tree_map(np.asarray, r["rollout"].records) for r in runs)
    gaps = {
        "obj_pos": np.abs(a.obj_pos - b.obj_pos).max(), "obj_quat": np.abs(a.obj_quat - b.obj_quat).max(),
        "q": np.abs(a.q - b.q).max(), "force": np.abs(a.grasp_wrench_w[..., :3] - b.grasp_wrench_w[..., :3]).max(),
        "moment": np.abs(a.grasp_wrench_w[..., 3:] - b.grasp_wrench_w[..., 3:]).max(),
        "tau": np.abs(a.tau - b.tau).max(), "scale": np.abs(a.scale - b.scale).max(),
    }  # fmt: skip
    assert all(gaps[k] < CONTACT_AGREE[k] for k in CONTACT_AGREE), gaps
    np.testing.assert_array_equal(a.in_contact, b.in_contact)
    m_mjx, m_c = (r["metrics"] for r in runs)
    assert float(m_mjx["t_first_contact_s"]) == float(m_c["t_first_contact_s"])
    assert 0.5 < float(m_c["t_first_contact_s"]) < 1.0 and a.in_contact[-1]
    # ... and the force the paper bounds: on the command within 0.02 N on both (measured:
    # 4.6e-3 N on the C engine, 1.2e-5 N on MJX), the mean within 1e-4 N of each other.
    for m in (m_mjx, m_c):
        assert float(m["contact_force_err_max_N"]) < min(0.02, metrics.FORCE_TOL)
    assert abs(float(m_mjx["contact_force_mean_N"]) - float(m_c["contact_force_mean_N"])) < 1e-4
    # The bar pressed: 10 N on the scale at the end, after a real approach.
    assert abs(b.scale[-1] - 10.0) < 0.02 and b.obj_pos[0, 2] - b.obj_pos[-1, 2] > 0.1


# The short fig5's impact on the crowned rubber pad (scenes/dual_bar_scale.xml), float64:
# the whole run's peak internal force along Y, the impact included, as measured on each
# engine (BENCHMARKS.md, "The impact on the scale"; on the flat stiff pad it was 7.29 N).
# The tolerance is a few times the spread measured: MJX against the C engine 7e-5 N, the
# C engine with the scale's damping changed by one part in a million 1.2e-7 N.
IMPACT_PEAK_Y = {"mjx": 0.46589, "c": 0.46596}
IMPACT_TOL = 3e-4


@pytest.mark.slow
@pytest.mark.xdist_group("dual_bar_scale")
def test_short_fig5_impact_peak_is_what_the_crowned_pad_measures():
    import shared

    for engine in ("mjx", "c"):
        m = shared.run("fig5", engine)["metrics"]
        peak = np.asarray(m["int_force_max_N"])
        assert abs(float(peak[1]) - IMPACT_PEAK_Y[engine]) < IMPACT_TOL, (engine, peak)
        assert float(peak.max()) == float(peak[1])  # the squeeze along the bar is the largest
