"""Worlds that no controller can pass, told from their draws alone, and their oracle.

Contact tasks (figure 5). The law estimates the external force from the wrist sensors
(eq. 9, with the controller's object model): at rest,
``F̂_ext = −m_model g − F̂``, ``F̂`` the measured net hand wrench on the object. The true
hand wrench is ``F = −F_env − m_true g`` (the object at rest on the scale) and the wrist
sensors read it with their biases, ``F̂ = F + B`` (``B`` the sensors' biases taken to world
axes and summed: ``B = Σ_i R_world_sensor_i b_i``). Along the pressing direction (world
+Z) the law settles where ``F̂_ext,z = F_d`` — whatever its gains: the position command
follows the contact point there, so neither stiffness nor damping holds a force at rest,
and the weights Q and the internal-force PI act on other components — so the scale reads::

    F_env,z = F_d + B_z + (m_true − m_model) · |g|.

A world whose offset ``|B_z + Δm |g||`` reaches the contact-force tolerance (0.5 N) settles
outside the bound whatever the controller does: it is *infeasible* for every gain set.
The sensor frames are taken at the home pose (the bar descends without turning). The
bias enters only through the sensors' sum along Z: two sensors with opposite biases cancel.

An oracle run checks the argument: the same world with the biases and the mass error
removed (:func:`oracle_draws`) passes with the same gains where the gains are good.

Free motion (figure 4) has no such world: a net sensor bias enters the force estimate as
a constant disturbance that a stiffness holds with a position error ``|B| / K_p`` (as small
as a stiffer ``K_p`` makes it), and a bias difference reaches the true internal force only
through the internal-force PI's integral (a PI gain of zero leaves it out), so some gain
set always removes it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from objimp_jax import metrics, plant

RULE = (
    f"contact task: |sum of the wrist-sensor biases along the pressing direction + the object-mass error x g| "
    f">= {metrics.FORCE_TOL} N (the contact-force tolerance): the law settles the pressed force that far from its "
    "command whatever its gains"
)
G = 9.81  # m/s², the scenes' gravity


def sensor_rotations(scene: plant.Scene) -> np.ndarray:
    """(k, 3, 3) each wrist sensor's frame in world axes at the home pose."""
    d = plant.home_data(scene)
    return np.stack([np.asarray(d.site_xmat[arm.ft_site]).reshape(3, 3) for arm in scene.arms])


def contact_force_offset(scene: plant.Scene, draws: list[dict[str, Any]]) -> np.ndarray:
    """(W,) N: where each world's pressed force settles from its command (module docstring),
    from its wrist-sensor force biases (k, 3, sensor frames) and its object mass factors."""
    R = sensor_rotations(scene)
    m = float(scene.nominal.obj.mass)
    out = []
    for d in draws:
        b = np.asarray(d["wrench_bias"], float).reshape(scene.k, 3)
        bias_z = float(np.sum(np.einsum("kij,kj->ki", R, b)[:, 2]))
        dm = m * (float(d["object_mass_scale"]) - float(d["model_mass_scale"]))
        out.append(bias_z + dm * G)
    return np.asarray(out)


def infeasible_worlds(
    kind: str, scene: plant.Scene, draws: list[dict[str, Any]], bounds: metrics.Bounds = metrics.PAPER_BOUNDS
) -> dict[str, Any]:
    """Which worlds no controller can pass: ``infeasible`` (W,) bool, ``offset_N`` (W,)
    (contact tasks, against the experiment's contact-force tolerance ``bounds.force_tol``;
    zeros for free motion, which has none) and the ``rule``."""
    if kind == "free":
        return {"infeasible": np.zeros(len(draws), bool), "offset_N": np.zeros(len(draws)), "rule": None}
    off = contact_force_offset(scene, draws)
    return {"infeasible": np.abs(off) >= bounds.force_tol, "offset_N": off, "rule": RULE}


def oracle_draws(draw: dict[str, Any]) -> dict[str, Any]:
    """The same world with its wrist-sensor biases removed and the controller's object
    model set to the true object: what calibrating the sensors against the truth and
    weighing exactly would give."""
    return {
        **draw,
        "wrench_bias": np.zeros_like(np.asarray(draw["wrench_bias"])),
        "model_mass_scale": np.asarray(draw["object_mass_scale"]),
    }


def split_summary(passed: np.ndarray, infeasible: np.ndarray, wilson: Any) -> dict[str, Any]:
    """Pass counts and Wilson 95 % intervals of the feasible and the infeasible worlds apart."""
    passed, infeasible = np.asarray(passed, bool), np.asarray(infeasible, bool)
    out = {}
    for name, mask in (("feasible", ~infeasible), ("infeasible", infeasible)):
        n, k = int(mask.sum()), int((passed & mask).sum())
        out[name] = {
            "n_worlds": n,
            "n_pass": k,
            "pass_rate": k / n if n else None,
            "pass_rate_ci": list(wilson(k, n)),
        }
    return out


def oracle_summary(worlds: Any, passed: dict[str, np.ndarray], wilson: Any) -> dict[str, Any]:
    """The oracle run's record: its worlds, their ``pass`` flags, count and Wilson interval,
    and the count per bound (``passed``: ``pass`` and ``pass_*`` flags, one per world).
    The contact-force bound is the one the argument is about: its count shows the bias
    was the cause wherever another bound fails as well."""
    ok = np.asarray(passed["pass"], bool)
    k, n = int(ok.sum()), len(ok)
    return {
        "what": "the infeasible worlds with their wrist-sensor biases and object-mass error removed",
        "worlds": [int(w) for w in worlds],
        "pass": ok.tolist(),
        "n_pass": k,
        "pass_rate": k / n if n else None,
        "pass_rate_ci": list(wilson(k, n)),
        "per_bound_n_pass": {b[5:]: int(np.sum(v)) for b, v in passed.items() if b.startswith("pass_")},
    }
