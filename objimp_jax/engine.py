"""The batched engine: one world's closed-loop rollout on its own plant, the inputs that
differ per world (:class:`World`) and the ``in_axes`` that batch them.

Every batched job (sweep, Monte Carlo, replay, tune, baselines) vmaps the per-world
function of :func:`world_rollout` over a batch of :class:`World` and adds only what it
computes from the :class:`~objimp_jax.records.Rollout` (metrics, an objective, its
Jacobian). A world's plant is the scene's with the world's
:class:`~objimp_jax.perturb.PlantPerturbation` applied (:func:`perturbed`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import mjx_loop, perturb, plant
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.controller import Controller, Timing
from objimp_jax.plant import Scene, SensorNoise
from objimp_jax.records import Rollout
from objimp_jax.tasks import Task


@pytree_dataclass
class World:
    """What differs from one world to the next (a batch: a leading world axis B on every leaf).

    Attributes:
      ctrl: the controller: gains and nominal models.
      plants: the plant's perturbation (true object, grasps, arm links, joint friction).
      noise: the sensors' noise and bias.
      key: the PRNG key of the sensor noise.
      delay: () int32 actuation delay, physics steps (zero: the torques apply at the tick).
      jitter: (n_windows,) int32 per-window jitter of the actuation instant, physics steps.
    """

    ctrl: Controller
    plants: perturb.PlantPerturbation
    noise: SensorNoise
    key: Array
    delay: Array
    jitter: Array

    @property
    def n(self) -> int:
        """The number of worlds of a batch (its leading axis)."""
        return int(jnp.shape(self.key)[0])


def worlds(
    ctrl: Controller,
    plants: perturb.PlantPerturbation,
    noise: SensorNoise,
    key: Any,
    n_windows: int,
    dtype: Any,
    delay: Any = None,
    jitter: Any = None,
) -> World:
    """A batch of B worlds (a leading axis B on every argument): the plants in ``dtype``,
    ``delay`` (B,) and ``jitter`` (B, n_windows) as int32, zero where not given."""
    b = int(jnp.shape(key)[0])
    return World(
        ctrl=ctrl,
        plants=jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), plants),
        noise=noise,
        key=key,
        delay=jnp.zeros(b, jnp.int32) if delay is None else jnp.asarray(delay, jnp.int32),
        jitter=jnp.zeros((b, n_windows), jnp.int32) if jitter is None else jnp.asarray(jitter, jnp.int32),
    )


def scene(name: str, coulomb_scale: float = 0.0) -> Scene:
    """The shipped scene ``name`` (:func:`objimp_jax.plant.load_scene`), loaded once per
    process and x64 mode: its nominal models are built in the mode's float width and
    become constants of the programs built on it."""
    return _scene(bool(jax.config.jax_enable_x64), name, float(coulomb_scale))


@functools.cache
def _scene(x64: bool, name: str, coulomb_scale: float) -> Scene:
    return plant.load_scene(name, coulomb_scale=coulomb_scale)


def perturbed(sc: Scene, mx0: Any, d0: Any, plants: perturb.PlantPerturbation) -> tuple[Any, Any]:
    """One world's plant ``(mx, d0)``: the home state held by the perturbed grasps
    (:func:`objimp_jax.perturb.held_home`) and the perturbed model (:func:`objimp_jax.perturb.apply`)."""
    d0 = d0.replace(qpos=perturb.held_home(sc, d0.qpos, plants))
    return perturb.apply(mx0, sc, plants), d0


def world_rollout(
    sc: Scene, timing: Timing, n_windows: int, task_per_world: bool = False
) -> tuple[Callable[[Any, Any, Task, World], Rollout], tuple]:
    """The rollout of one world, ``(mx0, d0, task, world) -> Rollout`` over ``n_windows``
    arm windows on the world's plant (:func:`perturbed`), and its ``in_axes``: model and
    home state shared, the task shared or (``task_per_world``) batched, the world batched.
    The world's delay and jitter delay its torques (:mod:`objimp_jax.mjx_loop`); at zero
    (every world without drawn latency) the torques apply at the tick, so worlds with and
    without latency run one program."""
    run = mjx_loop.make_mjx_rollout(sc, timing, n_windows)

    def rollout(mx0: Any, d0: Any, task: Task, world: World) -> Rollout:
        mx, d = perturbed(sc, mx0, d0, world.plants)
        return run(mx, d, world.ctrl, task, world.noise, world.key, world.delay, world.jitter)

    return rollout, (None, None, 0 if task_per_world else None, 0)
