"""The precision check (``objimp bench --precision-check CONFIG``): how much float32 rounding
moves the closed loop, and where it comes from.

Two measurements, each in float32 and float64:

* ``held_bar``: the figure-4 bar held by the arms' primed torques, the law switched off (the
  torques stay constant) for ``HELD_STEPS`` physics steps: the step-to-step spread of each
  wrist force reading and its largest difference from the float64 run. The welds that
  hold the bar are stiff (time constant 2 ms), so the rounding of the positions they
  compare (about 1e-7 m at 1 m) becomes a force: this is the noise floor of every wrist
  reading, before any controller.
* ``monte_carlo``: every world of a Monte Carlo config run twice, with the config's gains
  and with the stiffness and damping times ``1 + CONTROL`` (the control of the solver
  check): how many worlds change pass to fail or back (the flip rate) and how far each
  metric moves, as a fraction of its bound.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import numpy as np

from objimp_jax import controller, plant, runtime
from objimp_jax.backends import mjx
from objimp_jax.bench.common import log, now
from objimp_jax.bench.solver_check import CONTROL, SCALES
from objimp_jax.experiments import batched, config, montecarlo, paper
from objimp_jax.plant import sense

HELD_STEPS = 2000
PRECISIONS = ("float32", "float64")


def held_bar(steps: int = HELD_STEPS) -> dict[str, Any]:
    """Wrist readings of the held figure-4 bar under constant torques, in both precisions."""
    series = {}
    for prec in PRECISIONS:
        with runtime.precision(prec) as dtype:
            runner = batched.Runner(paper.get("fig4"), dtype)
            scene, mx, d0 = runner.scene, runner.mx, runner.d0
            cs = controller.prime(runner.controller(), runner.task, sense(scene, d0.qpos, d0.qvel, d0.sensordata))
            act = plant.actuator_order(scene)
            d = mjx.forward(mx, d0.replace(ctrl=d0.ctrl.at[act].set(cs.tau.reshape(-1).astype(d0.ctrl.dtype))))

            def body(d, _, mx=mx, scene=scene):
                d = mjx.step(mx, d)
                return d, sense(scene, d.qpos, d.qvel, d.sensordata).F_wrist

            _, F = jax.jit(lambda d, body=body: jax.lax.scan(body, d, None, length=steps))(d)
            series[prec] = np.asarray(F, np.float64)  # (steps, k, 6)
    out: dict[str, Any] = {"steps": steps}
    for prec in PRECISIONS:
        out[f"{prec}_step_to_step_std_N"] = np.std(np.diff(series[prec][..., :3], axis=0), axis=0).tolist()
    diff = series["float32"] - series["float64"]
    out["float32_minus_float64_max_N"] = np.abs(diff[..., :3]).max(axis=(0, 1)).tolist()
    out["float32_minus_float64_rms_N"] = np.sqrt((diff[..., :3] ** 2).mean(axis=(0, 1))).tolist()
    return out


def _scaled(ctrls: Any, f: float) -> Any:
    g = ctrls.gains
    return ctrls.replace(gains=g.replace(kp=g.kp * f, kv=g.kv * f))


def monte_carlo(path: str | pathlib.Path) -> dict[str, Any]:
    """Every world of the Monte Carlo config at ``path``, with and without the control, in
    both precisions: pass counts, flips, and each metric's largest move over its bound."""
    cfg = config.load_montecarlo(path)
    out: dict[str, Any] = {"config": str(path), "n_worlds": cfg.n_worlds, "control": CONTROL}
    res = {}
    for prec in PRECISIONS:
        with runtime.precision(prec) as dtype:
            runner = montecarlo.make_runner(cfg, dtype)
            ctrl0 = runner.controller()
            draws = [
                montecarlo.sample_world(cfg, runner.scene.k, w, runner.scene.n_joints) for w in range(cfg.n_worlds)
            ]
            inputs = montecarlo.world_batch(cfg, runner, ctrl0, draws, np.arange(cfg.n_worlds))
            t0 = now()
            a = runner(inputs)
            b = runner(inputs.replace(ctrl=_scaled(inputs.ctrl, 1.0 + CONTROL)))
            log(f"precision check: {prec}, {cfg.n_worlds} worlds twice in {now() - t0:.1f} s")
            res[prec] = (a, b)
            ok_a, ok_b = a["pass"].astype(bool), b["pass"].astype(bool)
            moves = {}
            for k, (scale, _) in SCALES.items():
                if k in a:
                    d = np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)).reshape(cfg.n_worlds, -1).max(axis=1)
                    moves[k] = {"max": float(d.max() / scale), "median": float(np.median(d) / scale)}
            out[prec] = {
                "n_pass": int(ok_a.sum()),
                "n_flips": int((ok_a != ok_b).sum()),
                "flip_rate": float((ok_a != ok_b).mean()),
                "flipped_worlds": np.flatnonzero(ok_a != ok_b).tolist(),
                "control_move_over_bound": moves,
                "compile_s": runner.compile_s,
            }
    a32, a64 = res["float32"][0], res["float64"][0]
    out["float32_vs_float64"] = {
        "n_pass_differ": int((a32["pass"].astype(bool) != a64["pass"].astype(bool)).sum()),
        **{
            k: float(np.abs(np.asarray(a32[k], float) - np.asarray(a64[k], float)).max() / scale)
            for k, (scale, _) in SCALES.items()
            if k in a32
        },
    }
    return out


def precision_check(config_path: str | pathlib.Path) -> dict[str, Any]:
    """Both measurements of the module docstring."""
    return {"held_bar": held_bar(), "monte_carlo": monte_carlo(config_path)}
