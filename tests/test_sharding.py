"""Worlds sharded over several devices give the same results as on one (4 CPU devices):
the law alone, sharded against unsharded; and the closed-loop MJX rollout of the dual-PUMA
scene, each world the same on whichever device runs it, beside whichever worlds (one
compiled program, run with the worlds in order and moved one device along)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow  # a sharded rollout compiled in a subprocess

SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    assert len(jax.local_devices()) == 4, jax.local_devices()
    from objimp_jax import grasp, law, objects, params, sharding
    I3 = np.eye(3)
    gs = grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]))
    g = params.make_gains(gs, dtype=jnp.float64)
    obj = objects.ObjectParams(mass=jnp.asarray(0.5), inertia=jnp.diag(jnp.array([0.04, 0.001, 0.04])))
    rng = np.random.default_rng(0)
    n = 8
    meas = law.Measurement(
        R_world_obj=jnp.stack([jnp.eye(3)] * n), p_world_obj=jnp.asarray(rng.normal(size=(n, 3))),
        V_obj=jnp.asarray(rng.normal(size=(n, 6))), R_world_wrist=jnp.stack([jnp.stack([jnp.eye(3)] * 2)] * n),
        p_world_wrist=jnp.asarray(rng.normal(size=(n, 2, 3))), V_wrist=jnp.asarray(rng.normal(size=(n, 2, 6))),
        F_wrist=jnp.asarray(rng.normal(size=(n, 2, 6))))
    cmd = law.Command(R_d=jnp.eye(3), p_d=jnp.zeros(3), V_d=jnp.zeros(6), A_d=jnp.zeros(6), F_d=jnp.zeros(6),
                      f_int_d=jnp.zeros(12), r_obj_contact=jnp.zeros(3))
    st = law.init_object_state(gs, jnp.float64)
    def one(m):
        return law.object_module(law.LawModel(g, obj, gs, jnp.array([0, 0, -9.81]), 0.0022), st, m, cmd)[0].F_wrist_d

    f = jax.jit(jax.vmap(one))
    plain = f(meas)
    sharded_in = sharding.shard_worlds(meas)
    assert len(sharded_in.V_obj.sharding.device_set) == 4
    sharded = f(sharded_in)
    assert len(sharded.sharding.device_set) == 4
    np.testing.assert_allclose(np.asarray(sharded), np.asarray(plain), atol=1e-12)
    try:
        sharding.shard_worlds(jax.tree_util.tree_map(lambda x: x[:6], meas))
    except ValueError as e:
        assert "multiple of the 4 devices" in str(e)
    else:
        raise AssertionError("a batch of 6 on 4 devices must be refused")
    print("SHARDING OK")
    """
)


ROLLOUT_SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    assert len(jax.local_devices()) == 4, jax.local_devices()
    from objimp_jax.experiments import paper
    from objimp_jax import controller, mjx_loop, plant, sharding
    exp = paper.get("fig4")
    scene = plant.load_scene(exp.scene)
    timing = paper.timing_for(exp)
    dtype = jnp.float64
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=dtype), timing, dtype)
    task = paper.build_task(exp, scene, dtype)
    mx, d0 = mjx_loop.mjx_home(scene, dtype)
    run = mjx_loop.make_mjx_rollout(scene, timing, 3)

    def one(s):  # a world: the controller believes the bar's mass is s times what it is
        out = run(mx, d0, ctrl.replace(obj=ctrl.obj.replace(mass=ctrl.obj.mass * s)), task)
        return out.records.obj_pos, out.records.grasp_wrench_w, out.records.tau

    f = jax.jit(jax.vmap(one))
    s = jnp.asarray([0.8, 0.9, 1.1, 1.2], dtype)
    from objimp_jax.programs import FAST_COMPILER_OPTIONS as fast  # compile time
    # One program for worlds spread over the 4 devices, run twice: the worlds in order, and
    # rolled by one device (each world on another device, beside other worlds).
    ss = sharding.shard_worlds(s)
    exe = f.lower(ss).compile(compiler_options=fast)
    placed = exe(ss)
    assert len(placed[0].sharding.device_set) == 4
    moved = exe(sharding.shard_worlds(jnp.roll(s, 1)))
    # each device simulated its own world: world i's results come back where it was sent,
    # whichever device ran it
    for a, b in zip(placed, moved):
        np.testing.assert_allclose(np.roll(np.asarray(b), -1, axis=0), np.asarray(a), rtol=0, atol=1e-12)
    # and the worlds differ (the comparison is not of four copies of one world)
    assert np.max(np.abs(np.asarray(placed[2][0] - placed[2][3]))) > 1e-3
    print("ROLLOUT SHARDING OK")
    """
)


def _run_on_4_cpu_devices(script: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4 --xla_cpu_enable_concurrency_optimized_scheduler=false"
    env["JAX_PLATFORMS"] = "cpu"
    return subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def four_devices() -> subprocess.CompletedProcess:
    """Both scripts in one process on 4 CPU devices (one interpreter and JAX start)."""
    return _run_on_4_cpu_devices(SCRIPT + ROLLOUT_SCRIPT)


def test_sharded_worlds_match_unsharded(four_devices):
    assert "SHARDING OK" in four_devices.stdout.splitlines(), four_devices.stderr[-3000:]


def test_a_sharded_closed_loop_world_is_the_same_on_every_device(four_devices):
    assert four_devices.returncode == 0, four_devices.stderr[-3000:]
    assert "ROLLOUT SHARDING OK" in four_devices.stdout
