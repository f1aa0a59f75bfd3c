"""XLA compiler options of the programs that hold an MJCF arm model, and a lazy ``jit`` with them.

MJX's stages on an arm alone (a handful of bodies, one per tree level) run far slower than
they should with two of XLA's CPU settings: below backend optimisation level 1
(``XLA_FLAGS=--xla_backend_optimization_level=0``, or ``objimp tune``'s ``compile = "fast"``)
and with XLA's newer CPU fusion emitters (its default); a whole scene's kinematics and the
PUMA's DH model do not slow down (``tests/README.md`` gives the measurements). So every
program whose arguments hold an :class:`~objimp_jax.arm_mjcf.MjcfArm` compiles with
:data:`COMPILER_OPTIONS`, whatever the flags say.
"""

from __future__ import annotations

import functools
from typing import Any

import jax

from objimp_jax.arm_mjcf import MjcfArm

__all__ = ["COMPILER_OPTIONS", "backend_options", "compiler_options", "holds_mjcf_arm", "jit"]

# XLA's default backend level (3) and its older CPU fusion emitters. The CPU's option goes to
# CPU compiles only: a GPU's compiler refuses an option it does not know ("No such compile
# option"), so :func:`backend_options` leaves it out there.
COMPILER_OPTIONS = {"xla_backend_optimization_level": 3, "xla_cpu_use_fusion_emitters": False}


def holds_mjcf_arm(tree: Any) -> bool:
    """Whether the pytree ``tree`` holds an :class:`MjcfArm`."""
    leaves = jax.tree_util.tree_leaves(tree, is_leaf=lambda x: isinstance(x, MjcfArm))
    return any(isinstance(x, MjcfArm) for x in leaves)


def backend_options() -> dict[str, Any]:
    """:data:`COMPILER_OPTIONS` for the backend JAX compiles for (its default one): all of
    them on a CPU, elsewhere those that are not the CPU's own (``xla_cpu_*``)."""
    cpu = jax.default_backend() == "cpu"
    return {k: v for k, v in COMPILER_OPTIONS.items() if cpu or not k.startswith("xla_cpu_")}


class _BackendJit:
    """``jax.jit`` of ``fun`` made at first use, once the backend is known (a module may
    wrap its functions at import): calls and attributes (``lower``, ...) go to it."""

    def __init__(self, fun: Any, options: dict[str, Any], kwargs: dict[str, Any]) -> None:
        functools.update_wrapper(self, fun)
        self._fun, self._options, self._kwargs, self._jitted = fun, options, kwargs, None

    def _get(self) -> Any:
        if self._jitted is None:
            opts = {**backend_options(), **self._options}
            self._jitted = jax.jit(self._fun, compiler_options=opts, **self._kwargs)
        return self._jitted

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._get()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_fun", "_options", "_kwargs", "_jitted"):
            raise AttributeError(name)
        return getattr(self._get(), name)


def jit(fun: Any, **kwargs: Any) -> Any:
    """``jax.jit`` of a function of MJCF arm models, with :func:`backend_options` (what the
    package's own programs get from :func:`compiler_options`), made at the first call."""
    return _BackendJit(fun, kwargs.pop("compiler_options", {}), kwargs)


def compiler_options(tree: Any, options: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """XLA compiler options of a program of the arguments ``tree``: ``options``, with
    :func:`backend_options` where ``tree`` holds an MJCF arm model."""
    return {**(options or {}), **backend_options()} if holds_mjcf_arm(tree) else options
