"""Gains and law parameters as one validated pytree.

``Gains`` holds every tunable number of the coordination law. Its leaves are arrays, so
``Gains`` can be traced, vmapped over worlds and differentiated; validation happens once,
at the boundary, in :func:`make_gains` (and :func:`validate_gains` for gains built
elsewhere), with a one-line :class:`~objimp_jax.errors.ObjimpError` naming the field.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax._pytree import pytree_dataclass, static_field
from objimp_jax.errors import ObjimpError
from objimp_jax.grasp import GraspSet

# How the external wrench is estimated from eq. 9 (digest §4): with the commanded
# acceleration V̇_cmd, or with the ideal object's acceleration of the last cycle.
FEXT_COMMANDED = "commanded"
FEXT_IDEAL = "ideal"
FEXT_MODES = (FEXT_COMMANDED, FEXT_IDEAL)

# Which object module runs (objimp_jax.law): this paper's law, or one of the baselines it
# argues against, each in the same closed loop (same arm module, eq. 16).
VARIANT_LAW = "object_impedance"
VARIANT_SYMMETRIC = "symmetric"
VARIANT_MASTER_SLAVE = "master_slave"
VARIANT_NO_DISTRIBUTION = "no_distribution"
VARIANTS = (VARIANT_LAW, VARIANT_SYMMETRIC, VARIANT_MASTER_SLAVE, VARIANT_NO_DISTRIBUTION)
# Not a module of its own: the module named by the traced ``Gains.variant_index`` runs, so
# worlds of different variants share one compiled rollout (see :func:`per_world_variant`).
VARIANT_PER_WORLD = "per_world"


@pytree_dataclass
class Gains:
    """Gains of the object module (eq. 11–15) and the arm module (eq. 16).

    Attributes:
      kp: (6,) target stiffness, ``[N/m ×3, N·m/rad ×3]``, diagonal ``K_p`` (eq. 14).
      kv: (6,) target damping, ``[N·s/m ×3, N·m·s/rad ×3]``, diagonal ``K_v``.
      ideal_mass: () kg, mass ``m`` of the ideal object in ``I_od`` and ``Q_od`` (eq. 11).
      ideal_inertia: (3, 3) kg·m², ``I_d`` of the ideal object about ``C``.
      q_weights: (d,) positive diagonal of ``Q`` over the transmitted grasp components; a
        larger weight gives that component a smaller share of the load (eq. 15).
      int_kp: (d,) proportional gain of the internal-force PI (dimensionless), ≥ 0.
      int_ki: (d,) integral gain of the internal-force PI (1/s), ≥ 0.
      int_limit: (d,) anti-windup bound on the integral state, N·s (or N·m·s).
      null_damping: () 1/s, damping of the hands' free motion at non-rigid grasps: the
        choice of ``A_Id`` in eq. 12 (digest §6.9). Unused for rigid grasps.
      dls_lambda: () maximal damping of the damped least-squares inverse of ``J`` (eq. 16).
      sigma_threshold: () below this smallest singular value of ``J`` the damping ramps in
        and the arm reports ``near_singular``.
      fext_filter_tau: () s, time constant of a first-order low-pass filter on the
        external-force estimate (0: no filter, the paper's law).
      posture_kp: () 1/s², stiffness of a redundant arm's (n > 6 joints) self-motion about
        its rest posture, in the null space of ``J`` (:func:`objimp_jax.law.null_space_torque`).
        Unused for 6-joint arms.
      posture_kv: () 1/s, damping of that self-motion. Unused for 6-joint arms.
      fext_mode: static, ``"commanded"`` or ``"ideal"``: the acceleration used in the
        external-force estimate (eq. 9).
      variant: static, the object module: ``"object_impedance"`` (this paper's law, the
        default) or a baseline, ``"symmetric"``, ``"master_slave"``, ``"no_distribution"``
        (see :mod:`objimp_jax.law`). Static, so each variant compiles once; or
        ``"per_world"`` (:func:`per_world_variant`), where ``variant_index`` picks it.
      variant_index: () int32, the position of the variant in :data:`VARIANTS`; traced, so
        a batch of worlds may mix variants. Read only when ``variant`` is ``"per_world"``.
    """

    kp: Array
    kv: Array
    ideal_mass: Array
    ideal_inertia: Array
    q_weights: Array
    int_kp: Array
    int_ki: Array
    int_limit: Array
    null_damping: Array
    dls_lambda: Array
    sigma_threshold: Array
    fext_filter_tau: Array
    posture_kp: Array
    posture_kv: Array
    variant_index: Array
    fext_mode: str = static_field(default=FEXT_IDEAL)
    variant: str = static_field(default=VARIANT_LAW)


def check_variant(variant: Any) -> str:
    """``variant`` if it names a known object module, else a one-line ``ObjimpError``."""
    if not isinstance(variant, str) or variant not in VARIANTS:
        close = difflib.get_close_matches(str(variant), VARIANTS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ObjimpError(f"variant: unknown {variant!r}{hint}; known: {', '.join(VARIANTS)}")
    return variant


def per_world_variant(g: Gains) -> Gains:
    """``g`` with the object module chosen by its traced ``variant_index``: gains of
    different variants made so can be stacked into one batch and run by one compiled
    rollout. Every variant's module is then evaluated in each cycle (under ``vmap`` a
    ``lax.switch`` on a batched index selects among all branches), which costs little
    beside the physics."""
    return g.replace(variant=VARIANT_PER_WORLD)


def _six(name: str, value: Any, dtype: Any) -> Array:
    """Scalar, (trans, rot) pair or per-axis (6,) -> (6,)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(6, float(a))
    elif a.shape == (2,):
        a = np.repeat(a, 3)
    elif a.shape != (6,):
        raise ObjimpError(
            f"{name}: expected a number, [translation, rotation] or 6 per-axis values, got shape {a.shape}"
        )
    return jnp.asarray(a, dtype)


def _per_component(name: str, value: Any, grasps: GraspSet, dtype: Any, per_arm: bool) -> Array:
    """Scalar, per-arm (k,) [if allowed], per grasp axis (6,) or per component (d,) -> (d,)."""
    a = np.asarray(value, dtype=float)
    k, d = grasps.k, grasps.d
    if a.ndim == 0:
        return jnp.full(d, float(a), dtype)
    if a.shape == (d,):
        return jnp.asarray(a, dtype)
    if per_arm and a.shape == (k,):
        return jnp.asarray(np.repeat(a, grasps.dims), dtype)
    if a.shape == (6,):
        return jnp.asarray(grasps.per_component(jnp.asarray(a)), dtype)
    shapes = [
        "a number",
        *([f"{k} per-arm values"] if per_arm else []),
        "6 per-axis values",
        f"{d} per-component values",
    ]
    raise ObjimpError(f"{name}: expected {', '.join(shapes)}, got shape {a.shape}")


def make_gains(
    grasps: GraspSet,
    *,
    kp: float | Sequence[float] = (1500.0, 1600.0),
    kv: float | Sequence[float] = 20.0,
    ideal_mass: float = 1.0,
    ideal_inertia: float | Sequence[float] | Sequence[Sequence[float]] = (1.0, 1.0, 1.0),
    q_weights: float | Sequence[float] = 1.0,
    int_kp: float | Sequence[float] = 0.2,
    int_ki: float | Sequence[float] = 0.6,
    int_limit: float | Sequence[float] = 20.0,
    null_damping: float = 20.0,
    dls_lambda: float = 0.05,
    sigma_threshold: float = 0.02,
    fext_filter_tau: float = 0.0,
    posture_kp: float = 25.0,
    posture_kv: float = 10.0,
    fext_mode: str = FEXT_IDEAL,
    variant: str = VARIANT_LAW,
    dtype: Any = jnp.float32,
) -> Gains:
    """Build validated gains for a grasp set; defaults are the paper's experiment 1.

    ``kp``/``kv`` take a number, ``[translation, rotation]`` or 6 per-axis values;
    ``q_weights`` a number, one per arm, 6 per grasp axis or ``d`` per component;
    ``int_kp``/``int_ki``/``int_limit`` a number, 6 per grasp axis or ``d`` per component;
    ``ideal_inertia`` 3 principal moments or a 3×3 matrix; ``variant`` one of
    :data:`VARIANTS`.

    Raises:
      ObjimpError: a non-positive stiffness, damping, weight, mass or inertia, a negative
        PI gain, a wrong shape or a NaN, naming the field; an unknown variant.
    """
    if fext_mode not in FEXT_MODES:
        raise ObjimpError(f"fext_mode: expected one of {', '.join(FEXT_MODES)}, got {fext_mode!r}")
    check_variant(variant)
    I_d = np.asarray(ideal_inertia, dtype=float)
    if I_d.shape == (3,):
        I_d = np.diag(I_d)
    elif I_d.shape != (3, 3):
        raise ObjimpError(f"ideal_inertia: expected 3 moments or a 3x3 matrix, got shape {I_d.shape}")
    g = Gains(
        kp=_six("kp", kp, dtype),
        kv=_six("kv", kv, dtype),
        ideal_mass=jnp.asarray(ideal_mass, dtype),
        ideal_inertia=jnp.asarray(I_d, dtype),
        q_weights=_per_component("q_weights", q_weights, grasps, dtype, per_arm=True),
        int_kp=_per_component("int_kp", int_kp, grasps, dtype, per_arm=False),
        int_ki=_per_component("int_ki", int_ki, grasps, dtype, per_arm=False),
        int_limit=_per_component("int_limit", int_limit, grasps, dtype, per_arm=False),
        null_damping=jnp.asarray(null_damping, dtype),
        dls_lambda=jnp.asarray(dls_lambda, dtype),
        sigma_threshold=jnp.asarray(sigma_threshold, dtype),
        fext_filter_tau=jnp.asarray(fext_filter_tau, dtype),
        posture_kp=jnp.asarray(posture_kp, dtype),
        posture_kv=jnp.asarray(posture_kv, dtype),
        variant_index=jnp.asarray(VARIANTS.index(variant), jnp.int32),
        fext_mode=fext_mode,
        variant=variant,
    )
    validate_gains(g, grasps)
    return g


# field -> (shape given d, rule); rule is "positive" (> 0) or "nonneg" (≥ 0).
def _rules(d: int) -> dict[str, tuple[tuple[int, ...], str]]:
    return {
        "kp": ((6,), "positive"),
        "kv": ((6,), "positive"),
        "ideal_mass": ((), "positive"),
        "ideal_inertia": ((3, 3), "spd"),
        "q_weights": ((d,), "positive"),
        "int_kp": ((d,), "nonneg"),
        "int_ki": ((d,), "nonneg"),
        "int_limit": ((d,), "positive"),
        "null_damping": ((), "nonneg"),
        "dls_lambda": ((), "nonneg"),
        "sigma_threshold": ((), "positive"),
        "fext_filter_tau": ((), "nonneg"),
        "posture_kp": ((), "nonneg"),
        "posture_kv": ((), "nonneg"),
    }


def validate_gains(g: Gains, grasps: GraspSet) -> None:
    """Check concrete gains against a grasp set; raise ``ObjimpError`` naming the field."""
    for name, (shape, rule) in _rules(grasps.d).items():
        a = np.asarray(getattr(g, name), dtype=float)
        if a.shape != shape:
            raise ObjimpError(f"{name}: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ObjimpError(f"{name}: contains NaN or infinity")
        if rule == "positive" and not np.all(a > 0):
            raise ObjimpError(f"{name}: must be positive, got {a.ravel().tolist()}")
        if rule == "nonneg" and not np.all(a >= 0):
            raise ObjimpError(f"{name}: must not be negative, got {a.ravel().tolist()}")
        if rule == "spd" and (
            np.abs(a - a.T).max() > 1e-9 * max(1.0, np.abs(a).max()) or np.linalg.eigvalsh(a).min() <= 0
        ):
            raise ObjimpError(f"{name}: must be symmetric positive definite")
    if g.fext_mode not in FEXT_MODES:
        raise ObjimpError(f"fext_mode: expected one of {', '.join(FEXT_MODES)}, got {g.fext_mode!r}")
    index = np.asarray(g.variant_index)
    if index.shape != () or not 0 <= int(index) < len(VARIANTS):
        raise ObjimpError(f"variant_index: expected one integer in [0, {len(VARIANTS)}), got {index.tolist()}")
    if g.variant != VARIANT_PER_WORLD and VARIANTS[int(index)] != check_variant(g.variant):
        raise ObjimpError(f"variant_index: {int(index)} names {VARIANTS[int(index)]!r}, but variant is {g.variant!r}")


# ------------------------------------------------------------------ gains as table columns

AXIS_LABELS = ("x", "y", "z", "rx", "ry", "rz")  # 6 per-axis values: [force ×3, moment ×3]
SPLIT_LABELS = ("trans", "rot")  # [translation, rotation]
_COMPONENT_AXES = {"rigid": AXIS_LABELS, "point": ("x", "y", "z"), "frictionless": ("n",)}
_MATRIX_LABELS = tuple(a + b for a in "xyz" for b in "xyz")


def component_labels(grasps: GraspSet) -> tuple[str, ...]:
    """Names of the ``d`` transmitted grasp components: ``arm1_x`` ... ``arm1_rz`` for a
    rigid grasp, ``armI_x``/``_y``/``_z`` for a point contact, ``armI_n`` for a frictionless one."""
    return tuple(f"arm{i + 1}_{a}" for i, kind in enumerate(grasps.kinds) for a in _COMPONENT_AXES[kind])


def gain_columns(name: str, values: Sequence[Any], grasps: GraspSet | None = None) -> dict[str, np.ndarray]:
    """One numeric column per component of the gain ``name`` over table rows, ``values`` as
    configured (one per row): ``{suffix: (rows,) values}``.

    Values all given in one form keep its components: ``kp`` as 6 per-axis values gives
    ``x``, ``y``, ``z``, ``rx``, ``ry``, ``rz``; as ``[translation, rotation]`` gives ``trans``
    and ``rot``; a per-arm ``q_weights`` gives ``arm1`` ...; ``d`` per-component values give
    :func:`component_labels`; ``ideal_inertia`` gives ``xx``, ``yy``, ``zz`` (or the nine
    entries of a matrix). A row given as one number fills every component of the others'
    form; rows given in several forms are spread to the full form :func:`make_gains` builds
    (6 axes, ``d`` components, a 3×3 matrix). A scalar gain (every row one number) gives
    ``{"": values}``. ``grasps`` names per-component values (without it they are numbered).
    """
    arrays = [np.asarray(v, dtype=float) for v in values]
    shapes = {a.shape for a in arrays} - {()}
    if not shapes:
        return {"": np.asarray(arrays)}
    if len(shapes) == 1:  # one form (a number is that form with every component equal)
        arrays = [np.broadcast_to(a, next(iter(shapes))) for a in arrays]
    else:  # several forms: the full one
        if name in ("kp", "kv"):
            arrays = [np.asarray(_six(name, a, jnp.float64)) for a in arrays]
        elif name == "ideal_inertia":
            arrays = [np.diag(a) if a.shape == (3,) else a for a in arrays]
        elif grasps is not None and name in ("q_weights", "int_kp", "int_ki", "int_limit"):
            per_arm = name == "q_weights"
            arrays = [np.asarray(_per_component(name, a, grasps, jnp.float64, per_arm)) for a in arrays]
        else:  # no full form known: pad to the widest with NaN
            width = max(a.size for a in arrays)
            arrays = [np.concatenate([a.ravel(), np.full(width - a.size, np.nan)]) for a in arrays]
    flat = np.stack([a.ravel() for a in arrays])
    n = flat.shape[1]
    labels: tuple[str, ...] = tuple(str(i) for i in range(n))
    if name in ("kp", "kv") and n in (2, 6):
        labels = SPLIT_LABELS if n == 2 else AXIS_LABELS
    elif name == "ideal_inertia" and n in (3, 9):
        labels = ("xx", "yy", "zz") if n == 3 else _MATRIX_LABELS
    elif grasps is not None and n == grasps.d:
        labels = component_labels(grasps)
    elif name == "q_weights" and grasps is not None and n == grasps.k:
        labels = tuple(f"arm{i + 1}" for i in range(n))
    elif n == 6:
        labels = AXIS_LABELS
    return {s: flat[:, j] for j, s in enumerate(labels)}
