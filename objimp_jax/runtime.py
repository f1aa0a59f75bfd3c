"""JAX as every run of this project needs it, set before JAX starts a backend.

The command line and every job call :func:`configure_jax` first: the CPU scheduler flag,
x64 available, full-precision float32 matrix products, the device asked for, (across
hosts) JAX's multi-process runtime, and MJX imported quietly (:mod:`objimp_jax.backends`).
A run's float width is set here too, and only here: :func:`set_precision` and the
:func:`precision` context.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

from objimp_jax.errors import ObjimpError

DEVICES = ("cpu", "gpu")
PRECISIONS = ("float32", "float64")


def set_precision(name: str) -> Any:
    """Switch JAX's x64 mode for a run in ``name`` ("float32" or "float64") and return its
    float dtype. MJX in float32 needs x64 off (with it on, parts of the step promote to
    float64); arrays made afterwards take the mode's default width.

    Raises:
      ObjimpError: another name.
    """
    if name not in PRECISIONS:
        raise ObjimpError(f"unknown precision {name!r}; known: {', '.join(PRECISIONS)}")
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", name == "float64")
    return jnp.float64 if name == "float64" else jnp.float32


@contextlib.contextmanager
def precision(name: str) -> Iterator[Any]:
    """Run the block in ``name`` (:func:`set_precision`), yielding its float dtype; the
    previous x64 mode is restored on the way out."""
    import jax

    previous = jax.config.jax_enable_x64
    try:
        yield set_precision(name)
    finally:
        jax.config.update("jax_enable_x64", previous)


def configure_jax(
    device: str | None = None,
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> None:
    """Configure JAX for this project's runs (call before anything starts a backend).

    Args:
      device: ``"cpu"`` (JAX sees only the CPU), ``"gpu"`` (a GPU must be visible) or
        ``None`` (whatever JAX finds).
      coordinator: ``HOST:PORT`` of JAX's multi-process runtime (``jax.distributed``), with
        ``num_processes`` and this ``process_id``; ``None`` for a single process.

    Raises:
      ObjimpError: an unknown device, no GPU where one is asked for, or an incomplete
        multi-process setting.
    """
    if device is not None and device not in DEVICES:
        raise ObjimpError(f"unknown device {device!r}; known: {', '.join(DEVICES)}")
    # Set before JAX is imported: the CPU scheduler setting avoids stalls of batched MJX on
    # small CPUs; float64 makes single-world CPU reproductions match the C engine closely.
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_enable_concurrency_optimized_scheduler" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_enable_concurrency_optimized_scheduler=false").strip()
    if device == "cpu":
        os.environ["JAX_PLATFORMS"] = "cpu"
    import jax

    if device == "cpu":  # also where JAX was imported before this call (its backends not yet started)
        jax.config.update("jax_platforms", "cpu")
    set_precision("float64")  # x64 available: a run picks its own width (precision)
    # float32 matrix products at full precision: on recent GPUs XLA's default runs them in
    # TF32 (a 10-bit mantissa), too coarse for the constraint solver and the law
    # (docs/experiments.md, "Full-precision float32 matrix products on the GPU").
    # JAX_DEFAULT_MATMUL_PRECISION, when set, wins.
    if not os.environ.get("JAX_DEFAULT_MATMUL_PRECISION"):
        jax.config.update("jax_default_matmul_precision", "highest")
    from objimp_jax import backends  # noqa: F401 - MJX imported once, without its lines about absent backends
    from objimp_jax.programs import enable_xla_cache

    enable_xla_cache()  # compiled programs kept in the user's cache folder (objimp_jax.programs)
    _init_distributed(coordinator, num_processes, process_id)  # before anything starts a backend
    if device == "gpu" and jax.default_backend() != "gpu":
        raise ObjimpError("--device gpu: no GPU is visible to JAX")


def _init_distributed(coord: str | None, n: int | None, i: int | None) -> None:
    """``jax.distributed.initialize`` for ``coord`` (``HOST:PORT``), ``n`` processes, index ``i``."""
    if coord is None:
        if n is not None or i is not None:
            raise ObjimpError("--num-processes and --process-id need --coordinator HOST:PORT")
        return
    if n is None or i is None or n < 1 or not 0 <= i < n:
        raise ObjimpError(f"--coordinator needs --num-processes N >= 1 and --process-id in 0..N-1, got {n} and {i}")
    import jax

    jax.distributed.initialize(coordinator_address=coord, num_processes=n, process_id=i)
