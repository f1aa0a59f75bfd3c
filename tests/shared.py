"""The short experiments and the closed-loop runs the tests share.

Compiling an MJX closed loop costs 20-60 s on a 2-core CPU, and a program is one per
(scene, horizon, batch shape, dtype, solver setting): a move, a gain, a world's latency or
plant is an input of the program, not part of it. So every test takes its experiments
from here, on one horizon per scene (:data:`HORIZON`), and the runs several tests read
from the cached functions below: each distinct program is compiled once per session
(``tests/README.md`` lists them and the tests that use each).

* :func:`experiment`: the short version of each shipped experiment, through the API a user
  calls (:func:`objimp_jax.api.experiment`): the same scene, gains, task and solver
  setting, on a shorter timeline.
* :func:`run`: one world of it through :func:`objimp_jax.api.run` (``objimp reproduce``'s
  path), on MJX or the C engine, float64; cached for the session.
* :func:`variant_run`: the short fig4 with a baseline's object module (C engine).
* :func:`batch`: the README's batched worlds (:func:`objimp_jax.api.run_batch`, the
  production path) in float32 or float64; cached.
* :func:`compile_events`: counts what JAX traces and compiles inside a block.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import re
from typing import Any

import jax
import numpy as np

import objimp_jax as oj

# One horizon per scene, s. dual_bar: the descent of 1.5 cm in 0.15 s from t = 0.05 s
# (fig4's peak speed 1.7 times over) and 0.05 s of holding; dual_bar_scale: the approach
# in 0.9 s, contact near 0.72 s, the force window (from 1 s after contact) for the last
# 0.15 s; the three-arm plate: as dual_bar.
HORIZON = {"dual_bar": 0.25, "dual_bar_scale": 1.9}
HORIZON.update({f"triple_{k}": 0.25 for k in ("rigid", "point", "mixed", "frictionless")})
# ALOHA and the Pandas (C engine only: an MJX compile of the MJCF arms takes minutes on a CPU): the bar's
# descent as the others'; the press 6 cm down in 0.5 s onto the pad 5 cm below (contact
# near 0.40 s), the force ramped over 0.2 s, judged from 0.5 s after contact (the
# experiment's 1 s would leave no window in 1.1 s: SHORT_BOUNDS) for the last 0.2 s.
HORIZON.update({"aloha_bar": 0.25, "aloha_scale": 1.1, "panda_bar": 0.25, "panda_scale": 1.1})
FREE_MOVE = {"t0": 0.05, "T": 0.15}
CONTACT_MOVE = {"dp": (0.0, 0.0, -0.14), "t0": 0.05, "T": 0.9, "ramp": 0.2}
SHORT_MOVES: dict[str, dict[str, Any]] = {
    "fig4": {"dp": (0.0, 0.0, -0.015), **FREE_MOVE},
    "fig4-rot": {"angle": 0.05, **FREE_MOVE},
    "fig5": CONTACT_MOVE,
    # C starts to slide 0.5 s after contact and moves 3 cm along the bar in 0.5 s.
    "fig5-slide": {**CONTACT_MOVE, "slide_delay": 0.5, "slide_distance": 0.03, "slide_T": 0.5},
    **{
        f"tri-{k}": {"dp": (0.0, 0.0, -0.015), **FREE_MOVE}
        for k in ("rigid", "point", "mixed", "frictionless", "frictionless-push")
    },
    "aloha-descent": {"dp": (0.0, 0.0, -0.015), **FREE_MOVE},
    "panda-descent": {"dp": (0.0, 0.0, -0.015), **FREE_MOVE},
    "aloha-press": {"dp": (0.0, 0.0, -0.06), "t0": 0.05, "T": 0.5, "ramp": 0.2},
    "panda-press": {"dp": (0.0, 0.0, -0.06), "t0": 0.05, "T": 0.5, "ramp": 0.2},
}


# Bounds changed for a short run (the rest are the experiment's own).
SHORT_BOUNDS: dict[str, dict[str, Any]] = {
    "aloha-press": {"settle_after_contact": 0.5},
    "panda-press": {"settle_after_contact": 0.5},
}


def experiment(name: str) -> Any:
    """The short version of the shipped experiment ``name``: its scene, gains, task and
    solver setting, the scene's :data:`HORIZON`, the move of :data:`SHORT_MOVES` and the
    bounds with :data:`SHORT_BOUNDS`."""
    exp = oj.experiment(name, duration=HORIZON[oj.experiment(name).scene], move=copy.deepcopy(SHORT_MOVES[name]))
    if name in SHORT_BOUNDS:
        exp = dataclasses.replace(exp, bounds=dataclasses.replace(exp.bounds, **SHORT_BOUNDS[name]))
    return exp


@functools.cache
def run(name: str, engine: str = "mjx") -> dict[str, Any]:
    """One world of :func:`experiment` through :func:`objimp_jax.api.run`, float64."""
    return oj.run(experiment(name), engine=engine)


@functools.cache
def variant_run(variant: str) -> dict[str, Any]:
    """The short fig4 with the object module of a baseline (``Gains.variant``), C engine."""
    return oj.run(experiment("fig4"), gains={"variant": variant}, engine="c")


def forget_runs() -> None:
    """Drop the cached runs (not the compiled programs): the next call runs again."""
    run.cache_clear()
    variant_run.cache_clear()


# MJX against the C engine on the short fig4 (tests/test_closed_loop.py), float64: a few
# times what they agree to, measured over the whole run: object position 1.1e-7 m,
# orientation 1.9e-8, joints 8.3e-7 rad, hand forces 4.7e-3 N and moments 4.4e-4 N m,
# torques 2.1e-3 N m. The two engines integrate the same MuJoCo model and differ by their
# constraint solvers' convergence: while the bar is held still (before 0.05 s) to rounding
# (FIG4_HELD; measured 5.9e-13 m and 9.4e-7 N), while it accelerates (at 4 m/s², 25 times
# fig4's) to the solvers' tolerance. Both far below the tracking error (0.26 mm) that the
# comparison is meant to check.
FIG4_AGREE = {"obj_pos": 5e-7, "obj_quat": 8e-8, "q": 3.5e-6, "force": 2e-2, "moment": 2e-3, "tau": 1e-2}
FIG4_HELD = {"obj_pos": 3e-12, "force": 4e-6}


# The README's batch (tests/test_api.py): two worlds of the short fig4 with other dampings,
# the second with its object 1.1 times heavier than the controller believes.
BATCH_GAINS = ({"kv": 15.0}, {"kv": 25.0})
BATCH_MASS = (1.0, 1.1)


@functools.cache
def batch(precision: str) -> dict[str, np.ndarray]:
    """The README's batch through :func:`objimp_jax.api.run_batch` in ``precision``."""
    return oj.run_batch(experiment("fig4"), [dict(g) for g in BATCH_GAINS], list(BATCH_MASS), precision=precision)


# JAX's monitoring events of tracing a function, lowering it and compiling it with XLA.
COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


@contextlib.contextmanager
def compile_events():
    """A list that collects the names of the traces, lowerings and XLA compiles done in
    the block (empty: everything came from JAX's in-memory caches)."""
    seen: list[str] = []

    def listener(event: str, duration: float, **kwargs: Any) -> None:
        del duration, kwargs
        if event in COMPILE_EVENTS:
            seen.append(event)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def same_text_and_numbers(a: str, b: str, rtol: float = 1e-12, atol: float = 1e-15) -> bool:
    """The text between the numbers equal, the numbers within ``rtol`` (plus ``atol``): the
    scenes' poses are computed, and their last digits are rounding (another release of
    MuJoCo's kinematics writes 0.31550005951873394 for 0.3155000595187339)."""
    if _NUMBER.split(a) != _NUMBER.split(b):
        return False
    x, y = (np.array([float(v) for v in _NUMBER.findall(s)]) for s in (a, b))
    return x.shape == y.shape and bool(np.all(np.abs(x - y) <= atol + rtol * np.abs(y)))
