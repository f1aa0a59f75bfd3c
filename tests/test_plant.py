"""Sensing: sensor noise and bias reach the controller only; the records keep the truth."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import c_loop, controller, plant
from objimp_jax.experiments import paper


def _reading(k=2):
    z = jnp.zeros
    return plant.Sensed(
        R_world_obj=jnp.eye(3), p_world_obj=z(3), V_obj=z(6), q=z((k, 6)), qd=z((k, 6)), F_wrist=z((k, 6)), scale=z(())
    )


def test_noise_has_the_stated_bias_and_spread():
    noise = plant.SensorNoise(
        wrench_std=jnp.array([0.5, 0.5, 0.5, 0.02, 0.02, 0.02]),
        wrench_bias=jnp.full((2, 6), 0.3),
        q_std=jnp.asarray(1e-3),
    )
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    out = jax.vmap(lambda k: plant.add_noise(_reading(), noise, k))(keys)
    F = np.asarray(out.F_wrist)
    np.testing.assert_allclose(F.mean(axis=0), 0.3, atol=0.03)
    np.testing.assert_allclose(F.std(axis=0)[:, :3], 0.5, rtol=0.05)
    np.testing.assert_allclose(F.std(axis=0)[:, 3:], 0.02, rtol=0.05)
    np.testing.assert_allclose(np.asarray(out.q).std(), 1e-3, rtol=0.05)
    again = jax.vmap(lambda k: plant.add_noise(_reading(), noise, k))(keys)
    np.testing.assert_array_equal(np.asarray(again.F_wrist), F)  # deterministic for a key


@pytest.mark.slow
def test_biased_sensors_move_the_controller_not_the_records():
    """A 2 N bias on both wrist sensors along their z: the controller believes in an
    external force and moves the bar, but the recorded hand wrenches are the simulator's:
    their vertical sum is m (z̈ + g) of the bar's recorded motion (Newton, no scale)."""
    exp = dataclasses.replace(paper.get("fig4"), duration=0.1, move=dict(dp=(0.0, 0.0, 0.0), angle=0.0, t0=1.0, T=1.0))
    scene = plant.load_scene(exp.scene, coulomb_scale=0.0)
    timing = paper.timing_for(exp)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=jnp.float64), timing, jnp.float64)
    task = paper.build_task(exp, scene, jnp.float64)
    n = round(exp.duration / (timing.arm_every * scene.dt))
    bias = jnp.zeros((2, 6)).at[:, 2].set(2.0)
    noise = plant.SensorNoise(wrench_std=jnp.zeros(6), wrench_bias=bias, q_std=jnp.asarray(0.0))
    clean = c_loop.run_c(scene, ctrl, task, timing, n)
    biased = c_loop.run_c(scene, ctrl, task, timing, n, noise=noise, key=jax.random.PRNGKey(1))
    rec = jax.tree_util.tree_map(np.asarray, biased.records)
    fz = rec.grasp_wrench_w[:, :, 2].sum(axis=1)
    h = rec.t[1] - rec.t[0]
    zdd = (rec.obj_pos[2:, 2] - 2 * rec.obj_pos[1:-1, 2] + rec.obj_pos[:-2, 2]) / h**2
    # Within 0.15 N (second differences at 1.7 ms); biased readings would be 4 N off.
    np.testing.assert_allclose(fz[3:-1], 0.5 * (zdd[2:] + 9.81), atol=0.15)
    assert np.abs(fz - 0.5 * 9.81).max() > 0.5  # the bias did move the bar
    assert np.abs(np.asarray(biased.records.f_ext_hat_w - clean.records.f_ext_hat_w)).max() > 1.0


def test_the_object_is_the_scenes_free_body_whatever_its_name():
    """The object is found by its free joint: renamed (a plate called "plate"), the scene
    resolves to the same addresses and nominal models; a second free body is refused."""
    import mujoco

    from objimp_jax.errors import ObjimpError
    from objimp_jax.scenes import scene_path

    spec = mujoco.MjSpec.from_file(str(scene_path("triple_rigid")))
    ref = plant.scene_from_model("triple_rigid", spec.compile())
    spec.body("bar").name = "plate"
    spec.joint("bar_free").name = "plate_free"
    renamed = plant.scene_from_model("renamed", spec.compile())
    assert mujoco.mj_id2name(renamed.model, mujoco.mjtObj.mjOBJ_BODY, renamed.obj_body) == "plate"
    assert (renamed.obj_body, renamed.obj_qpos_adr, renamed.obj_dof_adr) == (ref.obj_body, ref.obj_qpos_adr,
                                                                              ref.obj_dof_adr)  # fmt: skip
    for a, b in zip(jax.tree_util.tree_leaves(renamed.nominal), jax.tree_util.tree_leaves(ref.nominal), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    spec.worldbody.add_body(name="loose", pos=[0, 0, 2]).add_freejoint()
    spec.body("loose").add_geom(size=[0.01, 0, 0])
    with pytest.raises(ObjimpError, match="2 free joints; it needs exactly one"):
        plant.scene_from_model("two_free", spec.compile())
