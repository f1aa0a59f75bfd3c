"""Worlds spread over devices: the world axis of a batch split over a one-axis mesh, and what
all worlds share copied to every device."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np


def _over(devices: list[Any], axis: str | None) -> jax.sharding.NamedSharding:
    """Leading axis split over a one-axis ``("worlds",)`` mesh of ``devices``, or (``None``)
    every array whole on each device."""
    mesh = jax.sharding.Mesh(np.array(devices), ("worlds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(axis) if axis else jax.sharding.PartitionSpec())


def shard_worlds(tree: Any, devices: Any = None) -> Any:
    """Spread the leading (world) axis of every leaf over ``devices`` (all local devices by
    default).

    With one device the tree is put on it as it is. With several, the batch size must be a multiple
    of the device count; a ``jax.jit`` of a ``jax.vmap``-ed rollout then runs each device's
    worlds on that device (the computation is partitioned by the inputs' sharding).
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if len(devices) == 1:
        return jax.device_put(tree, devices[0])
    n = {x.shape[0] for x in jax.tree_util.tree_leaves(tree)}
    if len(n) != 1 or next(iter(n)) % len(devices):
        raise ValueError(f"world batch sizes {sorted(n)} must be one multiple of the {len(devices)} devices")
    return jax.device_put(tree, _over(devices, "worlds"))


def replicate(tree: Any, devices: Any) -> Any:
    """A copy of ``tree`` on every one of ``devices`` (what all worlds share: model, task),
    to go with a batch spread over them by :func:`shard_worlds`."""
    devices = list(devices)
    if len(devices) == 1:
        return jax.device_put(tree, devices[0])
    return jax.device_put(tree, _over(devices, None))
