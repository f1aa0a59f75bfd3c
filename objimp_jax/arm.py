"""The controller's nominal arm model: one interface, one implementation per kind of model.

This is the model the arm module (eq. 16 of the paper, feedback linearisation
``τ = M(q) q̈_d + h(q, q̇) + J(q)ᵀ F``) uses. It is built from each arm's own *nominal*
parameters, which may differ from the simulated plant. :class:`ArmModel` declares what
every model computes; the type of the model chooses how:

- :class:`objimp_jax.arm_dh.ArmParams`: the PUMA 560's standard DH parameters written out
  by hand (:func:`objimp_jax.arm_dh.puma560`), computed in closed form;
- :class:`objimp_jax.arm_mjcf.MjcfArm`: any serial arm, computed by MJX from an MJX model
  of the arm alone copied from its MJCF scene.

The law and the closed loop call the methods (``arm.fk(q)``; over stacked arms
``jax.vmap(lambda a, q: a.fk(q))(arms, q)``), so they run on both. ``friction``,
``min_singular_value`` and ``manipulability`` are the same for every model and are plain
functions here. The DH model stays as a check of the MJCF one (``tests/test_arm_mjcf.py``:
they agree to round-off on the PUMA scenes).

Conventions (shared by the whole project):

- Joints are counted from the base; ``q``, ``q̇``, ``q̈`` are (n,) (n = 6 for the DH model).
- The tool frame is the wrist force/torque sensor's frame; poses are ``(R, p)``, ``R``
  (3, 3), ``p`` (3,), of a frame in the world frame.
- Twists are ``[v; ω]`` (linear first), BODY twists (expressed in the moving frame);
  wrenches are ``[f; τ]``. The body Jacobian maps ``q̇`` to the tool's body twist, rows
  ``[v; ω]`` in tool axes, column j for joint j; ``V̇_tool_body = J q̈ + J̇ q̇``.
- Joint torques: ``τ = M(q) q̈ + h(q, q̇)``, ``h = C(q, q̇) q̇ + g(q)``. ``M`` includes the
  rotor armature; friction is kept apart (see :func:`friction`). The tool carries no load.

Every method is written for one arm and one instant, is pure, and works under ``jit``,
``vmap`` and ``grad``. Outputs follow the model's dtype (float32 or float64).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import jax
import jax.numpy as jnp

__all__ = [
    "ArmModel",
    "friction",
    "manipulability",
    "min_singular_value",
]


@runtime_checkable
class ArmModel(Protocol):
    """The controller's model of one serial arm (or, stacked, of several: leading axis k)."""

    tau_max: jax.Array
    """(n,) joint torque limits (N m), symmetric."""
    q_min: jax.Array
    """(n,) lower joint limits (rad, or m for a slide)."""
    q_max: jax.Array
    """(n,) upper joint limits (rad, or m for a slide)."""
    viscous: jax.Array
    """(n,) joint viscous friction (N m s/rad), see :func:`friction`."""
    coulomb_pos: jax.Array
    """(n,) Coulomb friction for q̇ > 0 (N m, ≥ 0)."""
    coulomb_neg: jax.Array
    """(n,) Coulomb friction for q̇ < 0 (N m, ≤ 0)."""

    @property
    def dtype(self) -> jnp.dtype:
        """Floating dtype of the parameters; every output follows it."""
        ...

    @property
    def n(self) -> int:
        """Number of joints."""
        ...

    def link_poses(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World poses ``R_world_link`` (n, 3, 3), ``p_world_link`` (n, 3) of the link each joint moves."""
        ...

    def fk(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Forward kinematics of the tool frame: ``R_world_tool`` (3, 3), ``p_world_tool`` (3,)."""
        ...

    def body_jacobian(self, q: jax.Array) -> jax.Array:
        """Body Jacobian ``J`` (6, n) of the tool frame: ``V_tool_body = J q̇``."""
        ...

    def jacobian_and_jdot_qdot(self, q: jax.Array, qd: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``J`` (6, n) and the velocity-product term ``J̇ q̇`` (6,) in one pass, tool frame."""
        ...

    def jdot_qdot(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """Velocity-product term ``J̇ q̇`` (6,) of the tool's body twist (``q̈ = 0``)."""
        ...

    def rnea(self, q: jax.Array, qd: jax.Array, qdd: jax.Array, g: bool = True) -> jax.Array:
        """Inverse dynamics ``τ = M(q) q̈ + h(q, q̇)`` (n,), gravity only if ``g`` (static)."""
        ...

    def mass_matrix(self, q: jax.Array) -> jax.Array:
        """Joint-space inertia ``M(q)`` (n, n), armature included, symmetric positive definite."""
        ...

    def bias(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """Bias forces ``h(q, q̇) = C(q, q̇) q̇ + g(q)`` (n,): Coriolis, centrifugal, gravity."""
        ...

    def gravity(self, q: jax.Array) -> jax.Array:
        """Gravity torques ``g(q)`` (n,): the joint torques that hold the arm still."""
        ...

    def dynamics_terms(self, q: jax.Array, qd: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """What the arm module (eq. 16) needs at ``(q, q̇)``: ``J``, ``J̇ q̇``, ``M``, ``h``."""
        ...


def friction(params: ArmModel, qd: jax.Array, eps: float | jax.Array = 1e-2) -> jax.Array:
    """Smoothed joint friction: viscous plus asymmetric Coulomb.

    Sign convention: this returns the magnitude-and-sign of the torque that friction
    OPPOSES motion with; friction itself acts on the joint with ``-friction(params, q̇)``.
    To compensate, ADD it to the commanded torque:
    ``τ_comp = viscous * q̇ + coulomb_smooth(q̇)``. (Corke's ``robot.friction(q̇)`` returns the
    opposite sign: the torque friction exerts, negative for q̇ > 0.)

    With ``s = tanh(q̇ / eps)``,
    ``coulomb_smooth = ½ (c⁺ - c⁻) s + ½ (c⁺ + c⁻) s²``, which is smooth, zero at q̇ = 0,
    tends to ``c⁺`` for q̇ ≫ eps and to ``c⁻`` for q̇ ≪ -eps, and dissipates
    (``q̇ · coulomb_smooth ≥ 0``) whenever ``c⁺ ≥ 0 ≥ c⁻``.

    Args:
        params: the arm.
        qd: (n,) joint velocities (rad/s).
        eps: velocity scale of the smoothing (rad/s), > 0.

    Returns:
        (n,) friction compensation torques (N m).
    """
    qd = jnp.asarray(qd, dtype=params.dtype)
    s = jnp.tanh(qd / eps)
    c_pos, c_neg = params.coulomb_pos, params.coulomb_neg
    coulomb = 0.5 * (c_pos - c_neg) * s + 0.5 * (c_pos + c_neg) * s * s
    return params.viscous * qd + coulomb


def _scaled(J: jax.Array, length_scale: float | jax.Array) -> jax.Array:
    """``J`` with its linear rows divided by ``length_scale``, so the rows are commensurate."""
    scale = jnp.concatenate([jnp.full(3, 1.0 / length_scale, dtype=J.dtype), jnp.ones(3, dtype=J.dtype)])
    return J * scale[:, None]


def min_singular_value(J: jax.Array, length_scale: float | jax.Array = 1.0) -> jax.Array:
    """Smallest singular value of a (6, n) twist Jacobian, for singularity flags.

    Gradient-safe: its derivative ``u_minᵀ dJ v_min`` needs no division, so it stays finite
    at a singularity (σ_min = 0) and when singular values repeat.

    Args:
        J: (6, n) Jacobian with rows ``[v; ω]``.
        length_scale: characteristic length (m); the linear rows are divided by it so the
            rows are commensurate (rad/s). 1.0 uses J as given.

    Returns:
        () the smallest singular value.
    """
    s = jnp.linalg.svd(_scaled(J, length_scale), compute_uv=False)
    return s[-1]


def manipulability(J: jax.Array, length_scale: float | jax.Array = 1.0) -> jax.Array:
    """Yoshikawa manipulability ``|det J|`` of a square (6, 6) Jacobian.

    Equal to ``sqrt(det(J Jᵀ))`` without the square root, so it is gradient-safe at a
    singularity.

    Args:
        J: (6, 6) Jacobian with rows ``[v; ω]``.
        length_scale: characteristic length (m) dividing the linear rows.

    Returns:
        () the manipulability measure.
    """
    return jnp.abs(jnp.linalg.det(_scaled(J, length_scale)))
