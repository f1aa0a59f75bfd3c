"""Gains: broadcasting of the accepted forms and one-line refusals naming the field."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import grasp, params
from objimp_jax.errors import ObjimpError

I3 = np.eye(3)
BAR = grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]))


def test_defaults_are_the_papers_experiment_one():
    g = params.make_gains(BAR)
    np.testing.assert_allclose(g.kp, [1500] * 3 + [1600] * 3)
    np.testing.assert_allclose(g.kv, [20] * 6)
    np.testing.assert_allclose(g.int_kp, [0.2] * 12)
    np.testing.assert_allclose(g.int_ki, [0.6] * 12)
    np.testing.assert_allclose(g.ideal_inertia, np.eye(3))
    assert g.kp.dtype == jnp.float32 and g.fext_mode == params.FEXT_IDEAL


def test_accepted_forms_broadcast():
    g = params.make_gains(
        BAR, kp=[1, 2, 3, 4, 5, 6], kv=(7, 8), q_weights=(1.0, 3.0), int_ki=np.arange(6.0), dtype=jnp.float64
    )
    np.testing.assert_allclose(g.kp, [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(g.kv, [7, 7, 7, 8, 8, 8])
    np.testing.assert_allclose(g.q_weights, [1] * 6 + [3] * 6)
    np.testing.assert_allclose(g.int_ki, list(range(6)) * 2)
    assert g.kp.dtype == jnp.float64


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kp": 0.0}, "kp: must be positive"),
        ({"kp": [1, 2, 3]}, "kp: expected"),
        ({"kv": -1.0}, "kv: must be positive"),
        ({"kv": float("nan")}, "kv: contains NaN"),
        ({"q_weights": [1.0, 0.0]}, "q_weights: must be positive"),
        ({"q_weights": np.ones(5)}, "q_weights: expected"),
        ({"int_kp": -0.1}, "int_kp: must not be negative"),
        ({"int_ki": np.ones((2, 6))}, "int_ki: expected"),
        ({"ideal_mass": 0.0}, "ideal_mass: must be positive"),
        ({"ideal_inertia": [1.0, -1.0, 1.0]}, "ideal_inertia: must be symmetric positive definite"),
        ({"ideal_inertia": [[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]]}, "ideal_inertia: must be symmetric"),
        ({"int_limit": 0.0}, "int_limit: must be positive"),
        ({"fext_mode": "guess"}, "fext_mode: expected one of"),
    ],
)
def test_bad_gains_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ObjimpError) as e:
        params.make_gains(BAR, **kwargs)
    assert field in str(e.value) and "\n" not in str(e.value)


def test_validate_catches_gains_edited_after_construction():
    g = params.make_gains(BAR).replace(kp=jnp.full(6, -1.0))
    with pytest.raises(ObjimpError, match="kp: must be positive"):
        params.validate_gains(g, BAR)


def test_gains_are_a_pytree_with_static_mode():
    g = params.make_gains(BAR, fext_mode="commanded")
    leaves, tree = jax.tree_util.tree_flatten(g)
    assert len(leaves) == 15  # the fourteen gains and the traced variant index
    assert g.variant_index.dtype == jnp.int32 and int(g.variant_index) == params.VARIANTS.index(g.variant)
    assert jax.tree_util.tree_unflatten(tree, leaves).fext_mode == "commanded"
    doubled = jax.tree_util.tree_map(lambda x: 2 * x, g)
    np.testing.assert_allclose(doubled.kp, 2 * g.kp)


@pytest.mark.parametrize("bad", ["symetric", "pid", 3])
def test_unknown_variant_is_one_line_naming_the_known_ones(bad):
    with pytest.raises(ObjimpError) as e:
        params.make_gains(BAR, variant=bad)
    msg = str(e.value)
    assert msg.startswith("variant:") and "\n" not in msg
    assert all(v in msg for v in params.VARIANTS)
    if bad == "symetric":
        assert "did you mean 'symmetric'" in msg
    with pytest.raises(ObjimpError, match="variant"):
        params.validate_gains(params.make_gains(BAR).replace(variant=str(bad)), BAR)


def test_variant_is_static_and_changes_the_tree_not_the_gains():
    """The static variant changes the tree (one compile per variant); the leaves differ only
    in the traced index, so ``per_world_variant`` gives both the same tree (one batch)."""
    a, b = params.make_gains(BAR), params.make_gains(BAR, variant="master_slave")
    assert a.variant == params.VARIANT_LAW and b.variant == "master_slave"
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta != tb and len(la) == len(lb)
    for name in ("kp", "kv", "q_weights", "int_kp", "int_ki", "ideal_inertia"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert int(a.variant_index) == 0 and int(b.variant_index) == params.VARIANTS.index("master_slave")
    pa, pb = params.per_world_variant(a), params.per_world_variant(b)
    assert jax.tree_util.tree_structure(pa) == jax.tree_util.tree_structure(pb)
    params.validate_gains(pa, BAR)
