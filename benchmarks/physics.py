"""The MuJoCo C engine's physics alone: microseconds per ``mj_step`` of each scene on one
thread, the arms held at home by their gravity torques (``mujoco.rollout``, no Python in
the loop), the best of five runs. Run it under each MuJoCo release to compare them::

    python -m objimp_jax.bench.physics --out physics.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from objimp_jax import backends
from objimp_jax.backends import cpu_model
from objimp_jax.scenes import scene_path

SCENES = ("dual_bar", "dual_bar_scale", "triple_rigid", "aloha_bar", "aloha_scale")


def step_us(name: str, n_steps: int = 5000, repeats: int = 5) -> float:
    """µs per physics step of scene ``name`` from its home keyframe, every motor giving its
    joint's bias torque there (gravity and the held load, constant), one thread."""
    m = mujoco.MjModel.from_xml_path(str(scene_path(name)))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    u = np.array([d.qfrc_bias[m.jnt_dofadr[m.actuator_trnid[a, 0]]] / m.actuator_gear[a, 0] for a in range(m.nu)])
    ctrl = np.tile(u, (1, n_steps, 1))
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        mj_rollout.rollout(m, d, state[None], ctrl, nstep=n_steps)
        best = min(best, time.perf_counter() - t)
    return best / n_steps * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=None, help="JSON file to write")
    p.add_argument("--steps", type=int, default=5000, help="physics steps per run")
    args = p.parse_args(argv)
    rows = {name: step_us(name, args.steps) for name in SCENES}
    for name, us in rows.items():
        print(f"{name:16s} {us:7.2f} µs per mj_step ({1e6 / us:9.0f} steps/s, one thread)")
    doc = {
        "what": "the C engine's physics alone, µs per mj_step, one thread, arms held at home (best of 5)",
        "device": cpu_model(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "versions": backends.versions(),
        "steps": args.steps,
        "us_per_step": rows,
    }
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
