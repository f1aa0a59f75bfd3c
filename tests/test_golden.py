"""Golden end-to-end runs: every shipped experiment, shortened (:mod:`shared`), through the
API a user calls, with its key metrics against the committed values of
``tests/golden.json`` (float64; tolerances a few times the spread measured when they were
written, see :mod:`golden`; regenerate with ``python tests/golden.py``)."""

from __future__ import annotations

import json

import golden
import numpy as np
import pytest

pytestmark = pytest.mark.slow

DOC = json.loads(golden.GOLDEN.read_text())
# Experiments where rounding may decide a value: the press on the scale (tests/README.md,
# "Golden values").
UNSTABLE_ALLOWED = {"fig5", "fig5-slide", "aloha-press", "panda-press"}


def test_every_shipped_experiment_has_a_golden_case():
    from objimp_jax.experiments import paper

    assert {name for name, _ in golden.EXPERIMENT_CASES} == set(paper.EXPERIMENTS)
    assert set(DOC["cases"]) == {golden.case_id(*c) for c in golden.CASES}


def _param(name: str, engine: str):
    """A case, on the xdist worker of the other tests that share its runs and programs."""
    return pytest.param(
        name, engine, id=golden.case_id(name, engine), marks=pytest.mark.xdist_group(golden.group(name))
    )


@pytest.mark.parametrize(("name", "engine"), [_param(*c) for c in golden.CASES])
def test_key_metrics_match_their_golden_values(name, engine):
    """Every component within its own tolerance; a component (or flag) that rounding
    decides (``unstable``: it moved by more than a quarter of its value between the
    measured releases and compile settings) is no golden value and is not compared."""
    want = DOC["cases"][golden.case_id(name, engine)]
    got = golden.key_metrics(golden.result_of(name, engine))
    assert set(got) == set(want["metrics"])
    off = []
    for k, v in want["metrics"].items():
        skip = set(want.get("unstable", {}).get(k, ()))
        if isinstance(v, bool):
            if not skip and got[k] != v:
                off.append(f"{k}: {got[k]} (golden {v})")
            continue
        g, w, tol = (np.atleast_1d(np.asarray(x, float)) for x in (got[k], v, want["tolerance"][k]))
        for i in range(w.size):
            if i not in skip and not abs(g[i] - w[i]) <= tol[i]:
                off.append(f"{k}[{i}]: {g[i]:.9g} (golden {w[i]:.9g}, tolerance {tol[i]:.3g})")
    assert not off, "; ".join(off)


def test_unstable_components_are_few_and_named():
    """Only the contact experiments have values rounding decides, and each is listed."""
    for cid, case in DOC["cases"].items():
        if case.get("unstable"):
            assert cid.split("/")[0] in UNSTABLE_ALLOWED, (cid, case["unstable"])
