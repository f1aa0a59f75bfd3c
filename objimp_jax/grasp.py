"""Grasp types and the velocity and force maps between the object and the hands (eq. 1–6).

Frames: ``O`` the object frame at its centre of mass; ``c_i`` the grasp frame of arm ``i``,
fixed on the object; ``w_i`` the wrist (force/torque sensor) frame of arm ``i``.

Grasp type ``i`` is a selection matrix ``S_i`` (6 × d_i) whose orthonormal columns are the
directions, in ``c_i``, along which the hand can push the object and no relative motion
occurs:

* rigid grasp: ``S_i = I_6`` (d_i = 6);
* point contact with friction: ``S_i = [I_3; 0]`` (d_i = 3, force but no moment);
* frictionless point contact: ``S_i = [n; 0]`` (d_i = 1, force along the normal ``n``).

The maps (digest §3; subscripts checked by power conservation, digest §6.2):

* ``W = [Ad_{g_c1o}ᵀ … Ad_{g_cko}ᵀ]`` (6 × 6k): grasp-frame wrenches -> net wrench at ``O``;
  ``Wᵀ V_o`` gives the object's twist seen at every grasp frame.
* ``W_h = blockdiag(Ad_{g_ciwi}ᵀ)`` (6k × 6k): grasp-frame wrenches -> wrist wrenches
  (``F_w = W_h F_c``); ``W_hᵀ V_w`` gives the hands' twists seen at the grasp frames.
  The velocity constraint (4) is ``Sᵀ W_hᵀ V_w = Sᵀ Wᵀ V_o``.
* ``W_S = W S`` (6 × d): transmitted wrench components ``f`` (d) -> net wrench.
* ``W_SSH = W S Sᵀ W_h⁻¹`` (6 × 6k): measured wrist wrenches -> net wrench on the object
  (6); it is the dual of the velocity constraint: ``V_oᵀ W_SSH F_w = V_wᵀ F_w`` whenever the
  hands move as the grasps allow and ``F_w`` is transmittable.

A grasp set must control all six object directions, ``rank W_S = 6``; :func:`make_grasp_set`
refuses one that cannot and says, in words, which object motions escape it.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax import se3
from objimp_jax._pytree import pytree_dataclass, static_field
from objimp_jax.errors import ObjimpError

RIGID = "rigid"
POINT = "point"  # point contact with friction
FRICTIONLESS = "frictionless"  # frictionless point contact along a normal
KINDS = (RIGID, POINT, FRICTIONLESS)


def selection_matrix(kind: str, normal: Sequence[float] | None = None) -> np.ndarray:
    """``S_i`` (6 × d_i) of one grasp type; ``normal`` (3,) in the grasp frame, frictionless only."""
    if kind == RIGID:
        return np.eye(6)
    if kind == POINT:
        return np.eye(6)[:, :3]
    if kind == FRICTIONLESS:
        if normal is None:
            raise ObjimpError("frictionless grasp needs a contact normal (3 numbers)")
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ObjimpError(f"frictionless grasp normal must be a non-zero 3-vector, got {normal}")
        return np.concatenate([n / np.linalg.norm(n), np.zeros(3)])[:, None]
    raise ObjimpError(f"unknown grasp type {kind!r}; known: {', '.join(KINDS)}")


@pytree_dataclass
class GraspSet:
    """The grasps of ``k`` arms on one object.

    Attributes:
      R_obj_grasp: (k, 3, 3) orientation of each grasp frame ``c_i`` in the object frame.
      p_obj_grasp: (k, 3) position of each grasp frame in the object frame (m).
      kinds: static, the grasp type of each arm (``"rigid"``, ``"point"``, ``"frictionless"``).
      normals: static, the contact normal (in ``c_i``) of each frictionless grasp, else None.
    """

    R_obj_grasp: Array
    p_obj_grasp: Array
    kinds: tuple[str, ...] = static_field()
    normals: tuple[tuple[float, float, float] | None, ...] = static_field()

    @property
    def k(self) -> int:
        return len(self.kinds)

    @property
    def S_blocks(self) -> tuple[np.ndarray, ...]:
        return tuple(selection_matrix(kd, n) for kd, n in zip(self.kinds, self.normals, strict=True))

    @property
    def dims(self) -> tuple[int, ...]:
        """``d_i`` of each grasp."""
        return tuple(S.shape[1] for S in self.S_blocks)

    @property
    def d(self) -> int:
        """Total number of transmitted wrench components ``d = Σ d_i``."""
        return sum(self.dims)

    @property
    def S(self) -> np.ndarray:
        """``S = blockdiag(S_1 … S_k)`` (6k × d), eq. 1."""
        blocks = self.S_blocks
        out = np.zeros((6 * self.k, self.d))
        col = 0
        for i, Si in enumerate(blocks):
            out[6 * i : 6 * i + 6, col : col + Si.shape[1]] = Si
            col += Si.shape[1]
        return out

    @property
    def arm_of_component(self) -> np.ndarray:
        """(d,) index of the arm each transmitted component belongs to."""
        return np.repeat(np.arange(self.k), self.dims)

    def per_component(self, per_axis: Array) -> Array:
        """Spread a per-object-axis quantity (6,) onto the d grasp components.

        Component ``j`` of grasp ``i`` (column ``s`` of ``S_i``) gets ``Σ_a s_a² x_a``: the
        value of the grasp-frame axis it acts along (exact for axis-aligned columns).
        """
        per_axis = jnp.asarray(per_axis)
        return jnp.concatenate([jnp.asarray(Si.T**2, per_axis.dtype) @ per_axis for Si in self.S_blocks])


def make_grasp_set(
    kinds: Sequence[str],
    R_obj_grasp: Array,
    p_obj_grasp: Array,
    normals: Sequence[Sequence[float] | None] | None = None,
) -> GraspSet:
    """Build and check a grasp set (at the boundary, on concrete values).

    Raises:
      ObjimpError: fewer than two arms, unknown types, bad shapes or non-rotations, or a set
        that cannot control every object direction (rank W_S < 6), naming the directions.
    """
    kinds = tuple(str(kd) for kd in kinds)
    k = len(kinds)
    if k < 2:
        raise ObjimpError(f"a grasp set needs at least 2 arms, got {k}")
    normals = tuple(None if n is None else tuple(float(x) for x in n) for n in (normals or (None,) * k))
    if len(normals) != k:
        raise ObjimpError(f"grasp normals: expected {k} entries, got {len(normals)}")
    for kd, n in zip(kinds, normals, strict=True):
        selection_matrix(kd, n)  # validates kind and normal
    R = np.asarray(R_obj_grasp, dtype=float)
    p = np.asarray(p_obj_grasp, dtype=float)
    if R.shape != (k, 3, 3) or p.shape != (k, 3):
        raise ObjimpError(f"grasp poses: expected shapes ({k}, 3, 3) and ({k}, 3), got {R.shape} and {p.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
        raise ObjimpError("grasp poses contain NaN or infinity")
    for i in range(k):
        if np.abs(R[i].T @ R[i] - np.eye(3)).max() > 1e-6 or np.linalg.det(R[i]) < 0:
            raise ObjimpError(f"grasp {i}: orientation is not a rotation matrix")
    gs = GraspSet(
        R_obj_grasp=jnp.asarray(R_obj_grasp), p_obj_grasp=jnp.asarray(p_obj_grasp), kinds=kinds, normals=normals
    )
    missing = uncontrollable_directions(gs)
    if missing:
        raise ObjimpError(
            f"grasp set ({', '.join(kinds)}) cannot control all six object directions: " + "; ".join(missing)
        )
    return gs


def uncontrollable_directions(gs: GraspSet, tol: float = 1e-8) -> list[str]:
    """Object motions (object frame) the grasps exert no wrench against, in words.

    These are the twists ``V`` with ``W_Sᵀ V = 0``: the left null space of ``W_S``.
    Returns an empty list when ``rank W_S = 6``.
    """
    W_S = np.asarray(grasp_matrix(gs), dtype=float)
    U, s, _ = np.linalg.svd(W_S, full_matrices=True)
    s_full = np.zeros(6)
    s_full[: s.size] = s[:6]
    null = U[:, s_full <= tol * max(1.0, s_full.max())]
    return [_describe_twist(v) for v in _canonical_basis(null.T)]


def _canonical_basis(rows: np.ndarray) -> list[np.ndarray]:
    """Reduced row echelon form of a basis (rows), each row scaled to unit length.

    Makes the words of the rank message independent of the SVD's arbitrary basis: a null
    space spanned by coordinate directions is reported as exactly those directions.
    """
    A = rows.copy()
    out, r = [], 0
    for c in range(A.shape[1]):
        if r == A.shape[0]:
            break
        piv = r + int(np.argmax(np.abs(A[r:, c])))
        if abs(A[piv, c]) < 1e-9:
            continue
        A[[r, piv]] = A[[piv, r]]
        A[r] /= A[r, c]
        for i in range(A.shape[0]):
            if i != r:
                A[i] -= A[i, c] * A[r]
        r += 1
    for i in range(r):
        out.append(A[i] / np.linalg.norm(A[i]))
    return out


def _fmt(x: np.ndarray) -> str:
    x = np.where(np.abs(x) < 5e-4, 0.0, x)
    return "(" + ", ".join(f"{v:.3g}" for v in x) + ")"


def _describe_twist(V: np.ndarray) -> str:
    """Words for a unit twist ``[v; ω]`` in the object frame."""
    v, w = V[:3], V[3:]
    nw = np.linalg.norm(w)
    if nw < 1e-9:
        return f"it cannot translate the object along {_fmt(v / np.linalg.norm(v))}"
    axis = w / nw
    point = np.cross(w, v) / nw**2  # point on the screw axis closest to O
    pitch = float(w @ v) / nw**2
    if abs(pitch) < 1e-9:
        return f"it cannot turn the object about the axis along {_fmt(axis)} through {_fmt(point)}"
    return (
        f"it cannot move the object along the screw with axis {_fmt(axis)} through "
        f"{_fmt(point)}, pitch {pitch:.3g} m/rad"
    )


def object_map(gs: GraspSet) -> Array:
    """``W = [Ad_{g_c1o}ᵀ … Ad_{g_cko}ᵀ]`` (6, 6k): grasp-frame wrenches -> net wrench at O."""
    blocks = [se3.adjoint_inv(gs.R_obj_grasp[i], gs.p_obj_grasp[i]).T for i in range(gs.k)]
    return jnp.concatenate(blocks, axis=1)


def hand_map(R_grasp_wrist: Array, p_grasp_wrist: Array) -> Array:
    """``W_h = blockdiag(Ad_{g_ciwi}ᵀ)`` (6k, 6k) from the wrist poses in the grasp frames.

    Args:
      R_grasp_wrist: (k, 3, 3) orientation of wrist frame ``w_i`` in grasp frame ``c_i``.
      p_grasp_wrist: (k, 3) its position.
    """
    k = R_grasp_wrist.shape[0]
    A = [se3.adjoint(R_grasp_wrist[i], p_grasp_wrist[i]).T for i in range(k)]
    return _block_diag(A)


def hand_map_inv(R_grasp_wrist: Array, p_grasp_wrist: Array) -> Array:
    """``W_h⁻¹ = blockdiag(Ad_{g_ciwi}⁻ᵀ)`` (6k, 6k): wrist wrenches -> grasp-frame wrenches."""
    k = R_grasp_wrist.shape[0]
    A = [se3.adjoint_inv(R_grasp_wrist[i], p_grasp_wrist[i]).T for i in range(k)]
    return _block_diag(A)


def _block_diag(blocks: Sequence[Array]) -> Array:
    n = len(blocks)
    rows = []
    for i, B in enumerate(blocks):
        z = jnp.zeros_like(B)
        rows.append(jnp.concatenate([B if j == i else z for j in range(n)], axis=1))
    return jnp.concatenate(rows, axis=0)


def grasp_matrix(gs: GraspSet) -> Array:
    """``W_S = W S`` (6, d): transmitted wrench components -> net wrench at O."""
    W = object_map(gs)
    return W @ jnp.asarray(gs.S, W.dtype)


def wrist_to_net_map(gs: GraspSet, R_grasp_wrist: Array, p_grasp_wrist: Array) -> Array:
    """``W_SSH = W S Sᵀ W_h⁻¹`` (6, 6k), eq. 6: wrist wrenches -> net wrench on the object."""
    S = jnp.asarray(gs.S, gs.R_obj_grasp.dtype)
    return object_map(gs) @ S @ S.T @ hand_map_inv(R_grasp_wrist, p_grasp_wrist)


def weighted_pinv(A: Array, q: Array) -> Array:
    """Weighted right pseudo-inverse ``A^{Q+} = Q⁻¹ Aᵀ (A Q⁻¹ Aᵀ)⁻¹`` (n, m).

    For ``A`` (m, n) of full row rank and ``Q = diag(q)`` positive, ``x = A^{Q+} b`` is the
    solution of ``A x = b`` with the least ``xᵀ Q x``: a larger weight ``q_j`` gives component
    ``j`` a smaller share.
    """
    AQi = A / q[None, :]
    return jnp.linalg.solve(AQi @ A.T, AQi).T


def null_projector(A: Array, q: Array) -> Array:
    """``N = I − A^{Q+} A`` (n, n): ``A N = 0`` for any positive ``q`` (digest §6.5).

    ``N`` is idempotent and is the Q-orthogonal projector onto the null space of ``A``, so
    the split ``x = A^{Q+} A x + N x`` separates what reaches ``A x`` from what does not.
    """
    n = A.shape[1]
    return jnp.eye(n, dtype=A.dtype) - weighted_pinv(A, q) @ A
