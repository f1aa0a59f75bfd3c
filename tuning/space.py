"""The tunable subset of the gains, as one flat vector of log-values.

A :class:`Space` names which gains are tuned (the rest stay as the experiment sets them)
and maps a flat vector ``theta`` (P,) of log-values to :class:`objimp_jax.params.Gains`:
every tuned entry is ``exp(theta_j)`` (see :func:`objimp_jax.tuning.optim.from_log`), so it stays
positive whatever step the optimiser takes, and steps are relative.

Tunable names (``k`` arms, ``d`` transmitted grasp components):

========================  ====  ==================================================
name                      size  sets
========================  ====  ==================================================
``kp``, ``kv``            6     every axis of ``K_p`` / ``K_v`` ``[x y z, rx ry rz]``
``kp_trans``, ``kv_trans``  1   the three translational axes, one value
``kp_rot``, ``kv_rot``    1     the three rotational axes, one value
``int_kp``, ``int_ki``    1     every component of the internal-force PI, one value
``q_weights``             k     one weight per arm (all of its components)
``ideal_mass``            1     ``m`` of the ideal object
``ideal_inertia``         3     principal moments of ``I_d`` (a diagonal matrix)
``posture_kp``, ``_kv``   1     a redundant arm's self-motion stiffness / damping
========================  ====  ==================================================

The PI gains may be 0 (the paper's law without the internal-force loop), which has no
log: such a start is moved up to :data:`LOG_FLOOR` (1e-3), a PI gain too small to matter
over a run, and reported as such.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax.errors import ObjimpError
from objimp_jax.grasp import GraspSet
from objimp_jax.params import Gains
from objimp_jax.tuning.optim import from_log

LOG_FLOOR = 1.0e-3
# name -> (gains field, which entries; "all" or a slice of a (6,) field)
TUNABLE = (
    "kp", "kp_trans", "kp_rot", "kv", "kv_trans", "kv_rot", "int_kp", "int_ki", "q_weights", "ideal_mass",
    "ideal_inertia", "posture_kp", "posture_kv",
)  # fmt: skip
_FIELD = {
    "kp": "kp", "kp_trans": "kp", "kp_rot": "kp", "kv": "kv", "kv_trans": "kv", "kv_rot": "kv",
    "int_kp": "int_kp", "int_ki": "int_ki", "q_weights": "q_weights", "ideal_mass": "ideal_mass",
    "ideal_inertia": "ideal_inertia", "posture_kp": "posture_kp", "posture_kv": "posture_kv",
}  # fmt: skip
_SIX = {"kp": slice(0, 6), "kv": slice(0, 6), "kp_trans": slice(0, 3), "kv_trans": slice(0, 3),
        "kp_rot": slice(3, 6), "kv_rot": slice(3, 6)}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Space:
    """Which gains are tuned, and the layout of ``theta``.

    Attributes:
      names: tuned names, in ``theta``'s order.
      sizes: number of entries of each name.
      dims: static, transmitted components of each arm's grasp (``GraspSet.dims``).
    """

    names: tuple[str, ...]
    sizes: tuple[int, ...]
    dims: tuple[int, ...]

    @property
    def size(self) -> int:
        return int(sum(self.sizes))

    def labels(self) -> list[str]:
        """One label per entry of ``theta`` (``kp_trans``, ``kp[3]``, ``q_weights[1]`` ...)."""
        out = []
        for n, s in zip(self.names, self.sizes, strict=True):
            out += [n] if s == 1 else [f"{n}[{i}]" for i in range(s)]
        return out

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for n, s in zip(self.names, self.sizes, strict=True):
            out[n] = slice(i, i + s)
            i += s
        return out

    def theta_of(self, g: Gains) -> np.ndarray:
        """(P,) log-values of concrete gains (tied entries: their geometric mean; PI gains
        below :data:`LOG_FLOOR` are raised to it)."""
        out = []
        arm_first = np.cumsum((0, *self.dims[:-1]))
        for n in self.names:
            a = np.asarray(getattr(g, _FIELD[n]), dtype=float)
            if n in _SIX:
                v = a[_SIX[n]]
                v = v if n in ("kp", "kv") else np.array([np.exp(np.mean(np.log(v)))])
            elif n in ("int_kp", "int_ki"):
                v = np.array([np.exp(np.mean(np.log(np.maximum(a, LOG_FLOOR))))])
            elif n == "q_weights":
                v = a[arm_first]
            elif n == "ideal_inertia":
                v = np.diag(a)
            else:
                v = a.reshape(1)
            out.append(np.log(np.maximum(v, LOG_FLOOR)))
        return np.concatenate(out) if out else np.zeros(0)

    def gains(self, theta: Array, base: Gains) -> Gains:
        """``base`` with the tuned entries set to ``exp(theta)`` (traced; differentiable)."""
        values = from_log(theta)
        changes: dict[str, Array] = {}
        for n, sl in self.slices().items():
            v = values[sl].astype(getattr(base, _FIELD[n]).dtype)
            f = _FIELD[n]
            cur = changes.get(f, getattr(base, f))
            if n in _SIX:
                s = _SIX[n]
                cur = cur.at[s].set(v if n in ("kp", "kv") else jnp.broadcast_to(v[0], (s.stop - s.start,)))
            elif n in ("int_kp", "int_ki"):
                cur = jnp.broadcast_to(v[0], cur.shape)
            elif n == "q_weights":
                cur = jnp.repeat(v, np.asarray(self.dims), total_repeat_length=int(sum(self.dims)))
            elif n == "ideal_inertia":
                cur = jnp.diag(v)
            else:
                cur = v[0]
            changes[f] = cur
        return base.replace(**changes)


def make_space(names: list[str] | tuple[str, ...], grasps: GraspSet, where: str = "tune") -> Space:
    """A :class:`Space` over ``names``; an unknown name, a repeat or an overlap (``kp`` with
    ``kp_trans``) is a one-line error."""
    import difflib

    if not names:
        raise ObjimpError(f"{where}: params is empty: nothing to tune (choose from {', '.join(TUNABLE)})")
    seen: list[str] = []
    for n in names:
        if not isinstance(n, str) or n not in TUNABLE:
            close = difflib.get_close_matches(str(n), TUNABLE, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; tunable: {', '.join(TUNABLE)}"
            raise ObjimpError(f"{where}: unknown tunable parameter {n!r}{hint}")
        for other in seen:
            if other == n:
                raise ObjimpError(f"{where}: params lists {n!r} twice")
            if _FIELD[n] == _FIELD[other] and _overlap(n, other):
                raise ObjimpError(f"{where}: params {other!r} and {n!r} set the same gains; choose one")
        seen.append(n)
    size = {"kp": 6, "kv": 6, "q_weights": grasps.k, "ideal_inertia": 3}
    return Space(tuple(names), tuple(size.get(n, 1) for n in names), tuple(int(x) for x in grasps.dims))


def _overlap(a: str, b: str) -> bool:
    if a in _SIX and b in _SIX:
        sa, sb = _SIX[a], _SIX[b]
        return sa.start < sb.stop and sb.start < sa.stop
    return True


def gains_kwargs(g: Gains, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Keyword arguments of :func:`objimp_jax.params.make_gains` that rebuild the fields of
    ``g`` (all of them, or those the tuned ``names`` touch), as plain lists and floats."""
    fields = (
        ["kp", "kv", "ideal_mass", "ideal_inertia", "q_weights", "int_kp", "int_ki", "int_limit", "null_damping",
         "dls_lambda", "sigma_threshold", "fext_filter_tau", "posture_kp", "posture_kv"]
        if names is None
        else list(dict.fromkeys(_FIELD[n] for n in names))
    )  # fmt: skip
    out: dict[str, Any] = {}
    for f in fields:
        a = np.asarray(getattr(g, f), dtype=float)
        out[f] = float(a) if a.ndim == 0 else a.tolist()
    return out
