"""The one switch of a run's precision."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from objimp_jax import runtime
from objimp_jax.errors import ObjimpError


def test_precision_sets_the_mode_and_restores_the_callers():
    before = jax.config.jax_enable_x64
    with runtime.precision("float32") as dtype:
        assert dtype == jnp.float32 and not jax.config.jax_enable_x64
        with runtime.precision("float64") as inner:
            assert inner == jnp.float64 and jax.config.jax_enable_x64
        assert not jax.config.jax_enable_x64
    assert jax.config.jax_enable_x64 == before


def test_an_unknown_precision_is_refused_and_changes_nothing():
    before = jax.config.jax_enable_x64
    with pytest.raises(ObjimpError, match="unknown precision 'float16'"):
        runtime.set_precision("float16")
    assert jax.config.jax_enable_x64 == before
