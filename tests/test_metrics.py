"""The internal-wrench split of :mod:`objimp_jax.metrics`: squeezing shows up as internal
force, load sharing does not; for rigid grasps the split of transmitted components is the
six-axis split; at non-rigid grasps it counts only what the grasps transmit."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from objimp_jax import grasp, metrics, se3


def _world_wrenches(R_wg, S, f_S):
    """Hand wrenches (k, 6), world axes, from transmitted components in grasp axes."""
    F_g = (S @ f_S).reshape(-1, 6)
    return np.stack([np.concatenate([R @ F[:3], R @ F[3:]]) for R, F in zip(R_wg, F_g, strict=True)])


def _geometry(rng, k):
    p_o = rng.normal(size=3)
    R_wo = np.asarray(se3.so3_exp(jnp.asarray(rng.normal(size=3))))
    R_og = np.stack([np.asarray(se3.so3_exp(jnp.asarray(rng.normal(size=3)))) for _ in range(k)])
    p_og = rng.normal(size=(k, 3)) * 0.4
    return p_o, R_wo, R_og, p_og, p_o + p_og @ R_wo.T, np.einsum("ij,kjl->kil", R_wo, R_og)


def test_squeezing_is_internal_and_sharing_the_weight_is_not():
    p = np.array([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]])
    share = np.array([[0, 0, 4.9, 0, 0, 0], [0, 0, 4.9, 0, 0, 0]], float)
    np.testing.assert_allclose(metrics.internal_wrenches(jnp.asarray(p), jnp.asarray(share), jnp.zeros(3)), 0.0,
                               atol=1e-12)  # fmt: skip
    squeeze = share + np.array([[0, 3.0, 0, 0, 0, 0], [0, -3.0, 0, 0, 0, 0]])
    f_int = np.asarray(metrics.internal_wrenches(jnp.asarray(p), jnp.asarray(squeeze), jnp.zeros(3)))
    np.testing.assert_allclose(f_int[:, 1], [3.0, -3.0], atol=1e-12)
    np.testing.assert_allclose(np.delete(f_int, 1, axis=1), 0.0, atol=1e-12)


def test_transmitted_split_is_the_six_axis_split_for_rigid_grasps():
    rng = np.random.default_rng(3)
    p_o, _, _, _, p_w, R_wg = _geometry(rng, 3)
    F = rng.normal(size=(3, 6))
    S = np.eye(18)
    a = metrics.internal_wrenches(jnp.asarray(p_w), jnp.asarray(F), jnp.asarray(p_o))
    b = metrics.internal_wrenches_transmitted(jnp.asarray(p_w), jnp.asarray(F), jnp.asarray(p_o), jnp.asarray(R_wg), S)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-10)
    assert np.abs(np.asarray(a)).max() > 0.1  # random wrenches do squeeze


def test_transmitted_split_at_point_and_frictionless_grasps():
    """A minimum-norm distribution of a net wrench over the transmitted components has no
    internal part, though the six-axis split finds one; adding a null-space vector of
    ``W_S`` gives exactly that vector back."""
    rng = np.random.default_rng(4)
    p_o, _, R_og, p_og, p_w, R_wg = _geometry(rng, 3)
    gs = grasp.make_grasp_set(("rigid", "point", "frictionless"), R_og, p_og, normals=(None, None, (0.0, 0.0, 1.0)))
    S = gs.S
    # W_S at the actual pose, world axes about the COM
    blocks = []
    for i in range(3):
        T = np.kron(np.eye(2), R_wg[i])
        W_i = np.block([[np.eye(3), np.zeros((3, 3))], [np.asarray(se3.hat(jnp.asarray(p_w[i] - p_o))), np.eye(3)]])
        blocks.append(W_i @ T)
    W_S = np.concatenate(blocks, axis=1) @ S
    f_min = np.linalg.pinv(W_S) @ rng.normal(size=6)
    args = (jnp.asarray(p_w), None, jnp.asarray(p_o), jnp.asarray(R_wg), S)

    def split(f_S):
        F = jnp.asarray(_world_wrenches(R_wg, S, f_S))
        return np.asarray(metrics.internal_wrenches_transmitted(args[0], F, *args[2:])), F

    got, F = split(f_min)
    np.testing.assert_allclose(got, 0.0, atol=1e-10)
    assert np.abs(np.asarray(metrics.internal_wrenches(args[0], F, args[2]))).max() > 1e-3
    null = np.linalg.svd(W_S)[2][6:].T  # (d, d - 6) basis of W_S's null space
    n = null @ rng.normal(size=null.shape[1])
    got, _ = split(f_min + n)
    np.testing.assert_allclose(got, _world_wrenches(R_wg, S, n), atol=1e-10)
    # nothing is reported in a direction a grasp cannot push in
    frictionless = got[2, :3] @ R_wg[2]  # grasp axes
    np.testing.assert_allclose(frictionless[:2], 0.0, atol=1e-10)
    np.testing.assert_allclose(got[1:, 3:], 0.0, atol=1e-10)
