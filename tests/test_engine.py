"""The batched engine: the per-world rollout's ``in_axes``, a batch of worlds with its
latency zero-filled, the scene loaded once per x64 mode, and a runner that loads its
scene at most once."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import shared

from objimp_jax import engine, plant, runtime
from objimp_jax.experiments import batched, paper

SCENE = shared.experiment("fig4").scene


def test_the_world_is_batched_and_the_model_shared():
    sc = engine.scene(SCENE)
    timing = paper.timing_for(shared.experiment("fig4"))
    _, axes = engine.world_rollout(sc, timing, 3)
    assert axes == (None, None, None, 0)
    _, axes = engine.world_rollout(sc, timing, 3, task_per_world=True)
    assert axes == (None, None, 0, 0)


def test_a_batch_of_worlds_gets_zero_latency_where_none_is_drawn():
    with runtime.precision("float64") as dtype:
        runner = batched.Runner(shared.experiment("fig4"), dtype)
        b = 3
        ctrls = batched.stack([runner.controller()] * b)
        noise = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), runner.zero_noise())
        keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(b))
        w = runner.worlds(ctrls, np.ones(b), noise, keys)
    assert w.n == b
    assert w.delay.shape == (b,) and w.jitter.shape == (b, runner.n_windows)
    assert w.delay.dtype == w.jitter.dtype == jnp.int32 and not np.any(w.delay) and not np.any(w.jitter)
    assert w.plants.object_mass_scale.dtype == jnp.float64


def test_a_runner_loads_its_scene_at_most_once(monkeypatch):
    calls = []
    load = plant.load_scene
    monkeypatch.setattr(plant, "load_scene", lambda *a, **k: calls.append(a) or load(*a, **k))
    exp = shared.experiment("fig4")
    with runtime.precision("float64") as dtype:
        batched.Runner(exp, dtype)
        assert len(calls) <= 1
        batched.Runner(exp, dtype, latency=True)  # the same scene: not loaded again
        assert len(calls) <= 1


def test_the_scene_is_one_per_x64_mode():
    with runtime.precision("float32"):
        a = engine.scene(SCENE)
        assert engine.scene(SCENE) is a
    with runtime.precision("float64"):
        assert engine.scene(SCENE) is not a
