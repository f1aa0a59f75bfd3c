"""Closed loop on the dual-PUMA bar: MJX against the C engine, bounds, divergence flags,
batching, and the C loop's compiled helpers.

The short figure-4 descent of :mod:`shared` (1.5 cm in 0.15 s from t = 0.05 s, 0.25 s in
all) runs through the API on both engines; its MJX program is the README example's, and
the batch below is the README's batched program in float64 (the sweeps' program).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shared

from objimp_jax import c_loop, controller, metrics, plant
from objimp_jax.experiments import paper, reproduce

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("dual_bar")]

AGREE, HELD = shared.FIG4_AGREE, shared.FIG4_HELD


@pytest.fixture(scope="module")
def runs():
    return shared.run("fig4", "mjx"), shared.run("fig4", "c")


def test_mjx_and_c_engine_trajectories_agree(runs):
    mjx, c = (jax.tree_util.tree_map(np.asarray, r["rollout"].records) for r in runs)
    assert mjx.obj_pos.shape == c.obj_pos.shape == (round(0.25 / 1.7e-3), 3)
    np.testing.assert_allclose(mjx.t, c.t, rtol=0, atol=1e-12)
    gaps = {
        "obj_pos": np.abs(mjx.obj_pos - c.obj_pos).max(),
        "obj_quat": np.abs(mjx.obj_quat - c.obj_quat).max(),
        "q": np.abs(mjx.q - c.q).max(),
        "force": np.abs(mjx.grasp_wrench_w[..., :3] - c.grasp_wrench_w[..., :3]).max(),
        "moment": np.abs(mjx.grasp_wrench_w[..., 3:] - c.grasp_wrench_w[..., 3:]).max(),
        "tau": np.abs(mjx.tau - c.tau).max(),
    }
    assert all(gaps[k] < AGREE[k] for k in AGREE), gaps
    held = mjx.t < 0.05
    held_gaps = {
        "obj_pos": np.abs(mjx.obj_pos[held] - c.obj_pos[held]).max(),
        "force": np.abs(mjx.grasp_wrench_w[held, :, :3] - c.grasp_wrench_w[held, :, :3]).max(),
    }
    assert all(held_gaps[k] < HELD[k] for k in HELD), held_gaps
    # The commanded descent really happened (1.5 cm, less the tracking lag), so the
    # agreement is not trivial.
    lag = np.abs(c.obj_pos - c.obj_pos_cmd).max()
    assert c.obj_pos[0, 2] - c.obj_pos[-1, 2] == pytest.approx(0.015, abs=2 * lag) and lag < 1e-3
    assert np.abs(mjx.obj_pos - mjx.obj_pos_cmd).max() > 100 * AGREE["obj_pos"]  # measured: 500 times


def test_short_descent_meets_the_papers_bounds(runs):
    for r in runs:
        out = r["rollout"]
        m = metrics.free_motion_metrics(out.records)
        assert not bool(out.diverged) and not bool(out.near_singular) and not bool(out.saturated)
        assert np.all(np.asarray(m["pos_err_max_m"]) < metrics.POS_ERR_BOUND)
        assert np.all(np.asarray(m["int_force_max_N"]) < metrics.INT_FORCE_BOUND)
        assert bool(metrics.overall_pass(m, out.diverged)) and bool(r["metrics"]["pass"])


def test_true_wrenches_carry_the_bar(runs):
    """The hands' true vertical forces sum to the bar's weight while it is held still
    (before the move starts at 0.05 s), and to m (z̈ + g) while it moves."""
    for r in runs:
        rec = jax.tree_util.tree_map(np.asarray, r["rollout"].records)
        fz = rec.grasp_wrench_w[:, :, 2].sum(axis=1)
        still = (rec.t > 0.005) & (rec.t < 0.045)
        np.testing.assert_allclose(fz[still], 0.5 * 9.81, rtol=2e-3)  # measured 1.3e-3
        h = rec.t[1] - rec.t[0]
        zdd = (rec.obj_pos[2:, 2] - 2 * rec.obj_pos[1:-1, 2] + rec.obj_pos[:-2, 2]) / h**2
        moving = (rec.t[1:-1] > 0.06) & (rec.t[1:-1] < 0.19)
        assert np.abs(zdd[moving]).max() > 1.0  # it does accelerate
        # within 0.2 N (measured 0.1 N: second differences at 1.7 ms); the bar's inertia
        # alone is m |z̈| = 2 N.
        np.testing.assert_allclose(fz[1:-1][moving], 0.5 * (zdd[moving] + 9.81), atol=0.2)


def test_diverging_world_is_flagged_and_the_rollout_is_not_recompiled(runs):
    """A world whose state turns NaN is flagged, never silently kept; same compiled code."""
    program, (mx, d0, ctrl, task, *quiet) = reproduce.mjx_program(shared.experiment("fig4"))
    assert program.source == "memory"  # the README's and this module's run compiled it
    d_nan = d0.replace(qvel=d0.qvel.at[0].set(jnp.nan))
    with shared.compile_events() as compiled:
        out = jax.block_until_ready(program(mx, d_nan, ctrl, task, *quiet))
    assert bool(out.diverged) and not bool(runs[0]["rollout"].diverged)
    assert compiled == []


# The batched program against single runs of the same worlds, float64: equal to rounding,
# which the closed loop amplifies most in the internal wrench (its PI acts on it): a few
# times the largest difference measured over both worlds.
BATCH_AGREE = {
    "pos_err_max_m": 6e-10,
    "int_force_max_N": 1.5e-6,
    "int_force_y_max_N": 1.5e-6,
    "int_force_grasp_line_max_N": 1.5e-6,
    "int_moment_max_Nm": 1.5e-6,
    "rot_err_max_rad": 1e-8,
}  # fmt: skip  (measured: 1.5e-10 m, 3.8e-7 N, 3.1e-7 N m)


def test_vmap_over_worlds_matches_single_runs(runs):
    """The batched production program (two worlds: the nominal plant and one whose bar is
    20 % heavier than the controller believes, float64) gives each world the metrics of
    its own single run; the two differ."""
    exp = shared.experiment("fig4")
    program, (mx, d0, ctrl, task, *quiet) = reproduce.mjx_program(exp)
    scene = plant.load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    heavy = program(plant.scale_object(mx, scene, 1.2), d0, ctrl, task, *quiet)
    singles = [reproduce.experiment_metrics(exp, r) for r in (runs[0]["rollout"], heavy)]
    from objimp_jax import runtime
    from objimp_jax.experiments import batched

    with runtime.precision("float64") as dtype:
        b = batched.Runner(exp, dtype).run_gains([{}, {}], [1.0, 1.2])
    gaps = {}
    for w, single in enumerate(singles):
        for k, v in single.items():
            if v.dtype == bool:
                np.testing.assert_array_equal(b[k][w], v, err_msg=f"world {w}: {k}")
            else:
                gaps[k] = max(gaps.get(k, 0.0), float(np.max(np.abs(b[k][w] - v))))
    assert all(gaps[k] <= BATCH_AGREE[k] for k in gaps), gaps
    assert np.abs(b["pos_err_max_m"][1] - b["pos_err_max_m"][0]).max() > 1e-5
    # The heavier bar really is heavier: unknown to the controller, it sags below the
    # nominal one before the move starts (the estimate takes the extra weight for an
    # external force, which the impedance yields to).
    z = [np.asarray(r.records.obj_pos[:25, 2]) for r in (runs[0]["rollout"], heavy)]
    assert (z[0] - z[1]).mean() > 1e-4


def test_run_c_compiles_once_per_layout():
    """A second C-engine run (the same scene, or the same scene loaded again) traces and
    compiles nothing: the loop's jitted steps are built once, not per call."""
    exp = shared.experiment("fig4")
    timing = paper.timing_for(exp)

    def once(scene):
        ctrl = controller.nominal_controller(
            scene, paper.make_gains(exp, scene, dtype=jnp.float64), timing, jnp.float64
        )
        return c_loop.run_c(scene, ctrl, paper.build_task(exp, scene, jnp.float64), timing, 3)

    scene = plant.load_scene(exp.scene, coulomb_scale=0.0)
    first = once(scene)
    with shared.compile_events() as compiled:
        again = once(scene)
        other = once(plant.load_scene(exp.scene, coulomb_scale=0.0))
    assert compiled == []
    for r in (again, other):
        np.testing.assert_array_equal(np.asarray(r.records.obj_pos), np.asarray(first.records.obj_pos))


def test_the_c_loops_ticks_see_one_argument_signature_priming_included(monkeypatch):
    """Every call of each of the C loop's ticks, the priming passes' too, gets its arrays
    committed to a device or not alike: a jitted tick called on both compiles twice (for an
    MJCF arm model, whose MJX model is committed, 5 s each on a 2-core CPU). The controller
    is committed here as an MJCF arm model's is."""
    seen = {}

    def spying(name, f):
        def call(*args):
            leaves = jax.tree_util.tree_leaves(args)
            seen.setdefault(name, set()).add(tuple(x.committed for x in leaves if isinstance(x, jax.Array)))
            return f(*args)

        return call

    monkeypatch.setitem(c_loop._C_STEPS, False, tuple(spying(i, f) for i, f in enumerate(c_loop._C_STEPS[False])))
    exp = shared.experiment("fig4")
    timing = paper.timing_for(exp)
    scene = plant.load_scene(exp.scene, coulomb_scale=0.0)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=jnp.float64), timing, jnp.float64)
    c_loop.run_c(scene, jax.device_put(ctrl, jax.devices()[0]), paper.build_task(exp, scene, jnp.float64), timing, 3)
    assert set(seen) == {0, 1} and all(len(patterns) == 1 for patterns in seen.values()), seen


# float32 against float64 on the production path (the README's batch, tests/shared.py), per
# metric and per axis (x, y, z; rot_err is one number): the largest difference measured over
# both worlds and two compile settings of XLA (the tests' and XLA's defaults, MuJoCo 4.1.0;
# 2026-12-18), or the figure measured before over the tests' settings with and without XLA's
# older CPU emitters where that was larger (4.7e-6 m, 0.61 N, 0.045 N m, 1.6e-6 rad, each on
# the axis that carried it), with a quarter more as the tolerance (tests/README.md). float32
# loses most along the bar (Y), where the internal-force PI acts on wrist readings whose
# rounding the closed loop amplifies: the precision check's held bar
# (benchmarks/results/2026-12-15_precision-check_cpu.json) reads 0.14 N step to step and up
# to 0.46 N from float64 on its largest axis, 0.024 N on its smallest. The other axes lose
# 8 to 40 times less, and are held to their own figures. The figures are the largest over two
# CPUs: float32's rounding follows the vector width XLA compiles for, and on an Intel Xeon with
# AVX-512 (2026-12-22) the height's difference was 2.9e-6 m where the AMD EPYC's was 9.1e-7 m
# (the other figures within those above); on an AMD EPYC with AVX-512 (family 26, 2026-12-25)
# the moment about Y was 0.0062 N m (the tests' settings; 0.0033 with XLA's defaults) and the
# position along X 1.6e-6 m.
F32_GAP = {
    "pos_err_max_m": (1.6e-6, 4.7e-6, 2.9e-6),
    "int_force_max_N": (0.015, 0.61, 0.081),
    "int_moment_max_Nm": (0.045, 0.0062, 0.010),
    "rot_err_max_rad": 1.6e-6,
}


def test_float32_production_path_agrees_with_float64_within_its_measured_gap():
    b32, b64 = shared.batch("float32"), shared.batch("float64")
    assert b32["pos_err_max_m"].dtype == np.float32 and b64["pos_err_max_m"].dtype == np.float64
    for k, gap in F32_GAP.items():
        diff = np.abs(np.asarray(b32[k], float) - b64[k])  # (worlds, 3) or (worlds,)
        assert diff.shape[-1:] == np.shape(gap) or np.ndim(gap) == 0, k
        assert np.all(diff <= 1.25 * np.asarray(gap)), (k, diff.tolist())
    for k in ("pass", "pass_pos_err", "pass_int_force", "pass_int_moment", "diverged"):
        np.testing.assert_array_equal(b32[k], b64[k], err_msg=k)
    # The gap is float32's: the same batch in float64 repeats to the last bit.
    shared.batch.cache_clear()
    again = shared.batch("float64")
    for k, v in b64.items():
        np.testing.assert_array_equal(again[k], v, err_msg=k)


def test_a_float64_run_after_a_float32_one_has_float64_models():
    """regression: the batched program's scene was cached by name alone, so a float64 run
    made after a float32 one in the same process took the float32 scene: its arm and object
    models rounded to float32 became the program's constants (an internal force 2e-6 N off
    a fresh process's, and the program cache handed such a program to other processes)."""
    from objimp_jax import runtime
    from objimp_jax.experiments import batched

    exp = shared.experiment("fig4")
    with runtime.precision("float32") as dtype:
        first = batched.Runner(exp, dtype)
    with runtime.precision("float64") as dtype:
        runner = batched.Runner(exp, dtype)
        fresh = plant.load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    assert {str(x.dtype) for x in jax.tree_util.tree_leaves(first.scene.nominal.arms)} == {"float32"}
    for tree in ("arms", "obj"):
        got, want = (jax.tree_util.tree_leaves(getattr(s.nominal, tree)) for s in (runner.scene, fresh))
        assert all(a.dtype == jnp.float64 for a in got)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
