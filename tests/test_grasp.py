"""Grasp maps: power conservation, duality of eq. 4 and 6, null space, weighted split, rank check."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from objimp_jax import grasp, se3
from objimp_jax.errors import ObjimpError


def _rot(rng: np.random.Generator) -> np.ndarray:
    return np.asarray(se3.so3_exp(jnp.asarray(rng.normal(size=3))))


def random_grasp_set(rng: np.random.Generator, kinds: tuple[str, ...]) -> grasp.GraspSet:
    k = len(kinds)
    normals = [rng.normal(size=3) if kd == grasp.FRICTIONLESS else None for kd in kinds]
    R = np.stack([_rot(rng) for _ in range(k)])
    p = rng.normal(size=(k, 3)) * 0.5
    return grasp.make_grasp_set(kinds, R, p, normals)


def random_wrist_offsets(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([_rot(rng) for _ in range(k)]), rng.normal(size=(k, 3)) * 0.1


KIND_SETS = [
    (grasp.RIGID, grasp.RIGID),
    (grasp.RIGID, grasp.POINT, grasp.POINT),
    (grasp.POINT, grasp.POINT, grasp.POINT),
    (grasp.RIGID, grasp.RIGID, grasp.FRICTIONLESS),
    (grasp.POINT, grasp.POINT, grasp.POINT, grasp.FRICTIONLESS),
]


def test_object_map_is_force_at_grasp_point_moved_to_centre():
    """A pure force f at grasp point p_i gives the net wrench [R f; p_i × R f] at O."""
    rng = np.random.default_rng(0)
    gs = random_grasp_set(rng, (grasp.RIGID, grasp.RIGID))
    f = rng.normal(size=3)
    F_c = np.zeros(12)
    F_c[6:9] = f
    F_o = np.asarray(grasp.object_map(gs) @ F_c)
    R1, p1 = np.asarray(gs.R_obj_grasp[1]), np.asarray(gs.p_obj_grasp[1])
    np.testing.assert_allclose(F_o[:3], R1 @ f, atol=1e-12)
    np.testing.assert_allclose(F_o[3:], np.cross(p1, R1 @ f), atol=1e-12)


@settings(deadline=None, max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, len(KIND_SETS) - 1))
def test_power_is_conserved_through_the_grasps(seed, which):
    """Hands moving as the grasps allow, wrist wrenches the grasps transmit:
    V_oᵀ (W_SSH F_w) = V_hᵀ F_w = Σ V_wiᵀ F_wi, whatever the free hand motion."""
    rng = np.random.default_rng(seed)
    gs = random_grasp_set(rng, KIND_SETS[which])
    k, S = gs.k, gs.S
    R_cw, p_cw = random_wrist_offsets(rng, k)
    W = np.asarray(grasp.object_map(gs))
    Wh = np.asarray(grasp.hand_map(jnp.asarray(R_cw), jnp.asarray(p_cw)))
    W_SSH = np.asarray(grasp.wrist_to_net_map(gs, jnp.asarray(R_cw), jnp.asarray(p_cw)))
    V_o = rng.normal(size=6)
    # Hand twists at the grasp frames: the object's, plus anything in the free directions.
    free = (np.eye(6 * k) - S @ S.T) @ rng.normal(size=6 * k)
    V_h = np.linalg.solve(Wh.T, W.T @ V_o + free)
    # Velocity constraint (4) holds.
    np.testing.assert_allclose(S.T @ Wh.T @ V_h, S.T @ W.T @ V_o, atol=1e-10)
    # A transmittable wrist wrench: F_w = W_h S f.
    F_w = Wh @ S @ rng.normal(size=gs.d)
    np.testing.assert_allclose(V_o @ (W_SSH @ F_w), V_h @ F_w, rtol=1e-9, atol=1e-10)


@settings(deadline=None, max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, len(KIND_SETS) - 1))
def test_velocity_and_force_maps_are_dual(seed, which):
    """The map of eq. 6 is the transpose of the map of eq. 4: W_Sᵀ V_o = Sᵀ Wᵀ V_o and
    W_SSH = W_S Sᵀ W_h⁻¹, so ⟨V_o, W_S f⟩ = ⟨W_Sᵀ V_o, f⟩ for every f."""
    rng = np.random.default_rng(seed)
    gs = random_grasp_set(rng, KIND_SETS[which])
    R_cw, p_cw = random_wrist_offsets(rng, gs.k)
    W_S = np.asarray(grasp.grasp_matrix(gs))
    W_SSH = np.asarray(grasp.wrist_to_net_map(gs, jnp.asarray(R_cw), jnp.asarray(p_cw)))
    Wh_inv = np.asarray(grasp.hand_map_inv(jnp.asarray(R_cw), jnp.asarray(p_cw)))
    np.testing.assert_allclose(W_SSH, W_S @ gs.S.T @ Wh_inv, atol=1e-12)
    np.testing.assert_allclose(Wh_inv, np.linalg.inv(np.asarray(grasp.hand_map(R_cw, p_cw))), atol=1e-10)
    V_o, f = rng.normal(size=6), rng.normal(size=gs.d)
    velocity_side = gs.S.T @ np.asarray(grasp.object_map(gs)).T @ V_o  # eq. 4, right side
    np.testing.assert_allclose(V_o @ (W_S @ f), velocity_side @ f, rtol=1e-10)


@settings(deadline=None, max_examples=40)
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, len(KIND_SETS) - 1))
def test_null_space_term_never_reaches_the_net_wrench(seed, which):
    """W_SSH · (W_h S N f_int) = W_S N f_int = 0 for random grasps, Q and f_int."""
    rng = np.random.default_rng(seed)
    gs = random_grasp_set(rng, KIND_SETS[which])
    R_cw, p_cw = random_wrist_offsets(rng, gs.k)
    W_S = grasp.grasp_matrix(gs)
    q = jnp.asarray(np.exp(rng.uniform(-3, 3, size=gs.d)))
    N = grasp.null_projector(W_S, q)
    f_int = jnp.asarray(rng.normal(size=gs.d) * 10)
    Wh = grasp.hand_map(jnp.asarray(R_cw), jnp.asarray(p_cw))
    F_w = Wh @ jnp.asarray(gs.S) @ (N @ f_int)
    W_SSH = grasp.wrist_to_net_map(gs, jnp.asarray(R_cw), jnp.asarray(p_cw))
    np.testing.assert_allclose(W_SSH @ F_w, np.zeros(6), atol=1e-9)
    np.testing.assert_allclose(N @ N, N, atol=1e-9)  # a projector


@settings(deadline=None, max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, len(KIND_SETS) - 1))
def test_weighted_inverse_is_the_q_weighted_least_norm_split(seed, which):
    rng = np.random.default_rng(seed)
    gs = random_grasp_set(rng, KIND_SETS[which])
    A = np.asarray(grasp.grasp_matrix(gs))
    q = np.exp(rng.uniform(-2, 2, size=gs.d))
    b = rng.normal(size=6)
    x = np.asarray(grasp.weighted_pinv(jnp.asarray(A), jnp.asarray(q)) @ b)
    # Reference: the KKT system of min xᵀQx s.t. Ax = b.
    n = gs.d
    K = np.block([[2 * np.diag(q), A.T], [A, np.zeros((6, 6))]])
    x_ref = np.linalg.solve(K, np.concatenate([np.zeros(n), b]))[:n]
    np.testing.assert_allclose(x, x_ref, rtol=1e-8, atol=1e-10)
    # Any feasible perturbation costs more.
    N = np.asarray(grasp.null_projector(jnp.asarray(A), jnp.asarray(q)))
    dx = N @ rng.normal(size=n)
    assert (x + dx) @ (q * (x + dx)) >= x @ (q * x) - 1e-10


def test_changing_q_changes_shares_never_the_net_wrench():
    rng = np.random.default_rng(3)
    I3 = np.eye(3)
    gs = grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]))
    A = grasp.grasp_matrix(gs)
    F = jnp.asarray(rng.normal(size=6))
    f_equal = grasp.weighted_pinv(A, jnp.ones(12)) @ F
    f_biased = grasp.weighted_pinv(A, jnp.concatenate([jnp.ones(6), 4 * jnp.ones(6)])) @ F
    np.testing.assert_allclose(A @ f_equal, F, atol=1e-12)
    np.testing.assert_allclose(A @ f_biased, F, atol=1e-12)
    # Vertical load: equal weights split it equally; weight 4 on arm 2 gives it less (not
    # exactly a fifth: the least-norm split also trades grasp moments against forces).
    F_z = jnp.array([0, 0, 10.0, 0, 0, 0])
    fz_eq = grasp.weighted_pinv(A, jnp.ones(12)) @ F_z
    fz_b = grasp.weighted_pinv(A, jnp.concatenate([jnp.ones(6), 4 * jnp.ones(6)])) @ F_z
    np.testing.assert_allclose([fz_eq[2], fz_eq[8]], [5.0, 5.0], atol=1e-12)
    assert fz_b[2] > 7.0 and fz_b[8] < 3.0
    np.testing.assert_allclose(fz_b[2] + fz_b[8], 10.0, atol=1e-12)  # no vertical internal force
    assert np.abs(np.asarray(f_equal - f_biased)).max() > 1e-3


def _bar_grasps(kinds, normals=None):
    I3 = np.eye(3)
    return grasp.make_grasp_set(kinds, np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]), normals)


def test_rank_check_refuses_two_point_contacts_and_names_the_axis():
    with pytest.raises(ObjimpError) as e:
        _bar_grasps(("point", "point"))
    msg = str(e.value)
    assert "\n" not in msg
    assert "cannot turn the object about the axis along (0, 1, 0) through (0, 0, 0)" in msg


def test_rank_check_names_translations_for_two_frictionless_contacts():
    with pytest.raises(ObjimpError) as e:
        _bar_grasps(("frictionless", "frictionless"), [(0, 1, 0), (0, -1, 0)])
    msg = str(e.value)
    assert msg.count("cannot translate the object") == 2  # x and z escape
    assert msg.count("cannot turn the object") == 3


def test_rank_check_accepts_rigid_pairs_and_three_point_contacts():
    gs = _bar_grasps(("rigid", "rigid"))
    assert gs.d == 12 and grasp.uncontrollable_directions(gs) == []
    I3 = np.eye(3)
    tri = np.array([[0.3, 0, 0], [-0.15, 0.26, 0], [-0.15, -0.26, 0]])
    gs3 = grasp.make_grasp_set(("point",) * 3, np.stack([I3] * 3), tri)
    assert gs3.d == 9
    mixed = grasp.make_grasp_set(("rigid", "point"), np.stack([I3] * 2), tri[:2])
    assert mixed.d == 9


@pytest.mark.parametrize(
    ("kinds", "R", "p", "normals", "needle"),
    [
        (("rigid",), np.eye(3)[None], np.zeros((1, 3)), None, "at least 2 arms"),
        (("rigid", "glued"), np.stack([np.eye(3)] * 2), np.zeros((2, 3)), None, "unknown grasp type 'glued'"),
        (("rigid", "frictionless"), np.stack([np.eye(3)] * 2), np.zeros((2, 3)), None, "needs a contact normal"),
        (("rigid", "rigid"), np.stack([np.eye(3)] * 2), np.zeros((3, 3)), None, "expected shapes"),
        (("rigid", "rigid"), np.stack([np.eye(3), 2 * np.eye(3)]), np.zeros((2, 3)), None, "not a rotation"),
        (("rigid", "rigid"), np.stack([np.eye(3)] * 2), np.full((2, 3), np.nan), None, "NaN"),
    ],
)
def test_bad_grasp_sets_are_refused_in_one_line(kinds, R, p, normals, needle):
    with pytest.raises(ObjimpError) as e:
        grasp.make_grasp_set(kinds, R, p, normals)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_per_component_spreads_axis_values_by_grasp_type():
    I3 = np.eye(3)
    gs = grasp.make_grasp_set(
        ("rigid", "point", "frictionless"),
        np.stack([I3] * 3),
        np.array([[0.3, 0, 0], [0, 0.3, 0], [0, 0, 0.3]]),
        [None, None, (0, 0, 1)],
    )
    vals = np.asarray(gs.per_component(jnp.arange(1.0, 7.0)))
    np.testing.assert_allclose(vals, [1, 2, 3, 4, 5, 6, 1, 2, 3, 3])
    np.testing.assert_array_equal(gs.arm_of_component, [0] * 6 + [1] * 3 + [2])
