"""Build ``panda_bar.xml`` and ``panda_scale.xml``: two Franka Emika Pandas (7 joints each)
holding a bar, free and over a spring scale.

``python -m objimp_jax.scenes.build_panda`` writes both files beside this module (they are
committed; ``tests/test_panda.py`` checks that this script reproduces it) and
``--margins`` prints the placement's margins over the descent (scenes/README.md).

Layout: the arms face each other across the table, the left base at (-0.55, 0, 0), the
right one at (0.55, 0, 0) turned half a turn about Z, so the scene is symmetric under that
half turn about the vertical through the origin and both arms have the same joint angles.
The bar lies along world X between them, centre at (0, 0, BAR_HEIGHT); each hand points
straight down (sensor z = -Z) with its fingers closing across the bar (sensor x along
world Y), holding the bar GRASP_OFFSET from its centre, GRASP_REACH from its own base
axis. Each arm's home is solved from Menagerie's home posture (the hand down in front of
the base), which picks one posture of the redundant arm: the rest posture of its
self-motion (``objimp_jax.law.null_space_torque``). The reach and the height were chosen on
a grid (reach 0.35 ... 0.55 m, height 0.25 ... 0.45 m, 5 cm steps) by the smallest
singular value of the tool Jacobian and the smallest distance to a joint limit over a
descent of DESCENT: see :func:`margins`.
"""

from __future__ import annotations

import argparse
import pathlib

import mujoco
import numpy as np

from objimp_jax.scenes.build_aloha import (
    BAR_INERTIA,
    BAR_LENGTH,
    BAR_MASS,
    BAR_RADIUS,
    R_HALF_TURN,
    R_LEFT,
    SCALE_GAP,
    SCALE_PAD_HALF,
)
from objimp_jax.scenes.builder import ArmSpec, ObjectSpec, ScaleSpec, build_scene

HERE = pathlib.Path(__file__).resolve().parent
ARM_FILE = HERE / "panda.xml"
SENSOR_SITE = "ft_mount"

BASE_HALF_DISTANCE = 0.55  # m, along X
GRASP_REACH = 0.45  # m, horizontal distance from each base axis to its grasp point
GRASP_OFFSET = BASE_HALF_DISTANCE - GRASP_REACH  # 0.10 m from the bar centre
BAR_HEIGHT = 0.35  # m, bar axis above the bases' plane (the table)
DESCENT = 0.10  # m, the descent over which the margins are taken
# Menagerie's home posture, from which the home pose is solved.
Q_INIT = (0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853)

# The bar, the scale (its pad SCALE_GAP below the bar's lowest point at home) and the hands'
# frames at home (the left sensor frame: x along +Y, y along +X, z down) are ALOHA's. The
# Panda carries 3 kg: the 0.40 kg bar is far inside it.

HEADER = """\
{what}
Built by scenes/build_panda.py (python -m objimp_jax.scenes.build_panda) with
objimp_jax.scenes.builder from scenes/panda.xml; do not edit by hand. See scenes/README.md.

Two Franka Emika Pandas (7 joints): left base at (-0.55, 0, 0), right base at (0.55, 0, 0)
turned half a turn about Z. Bar along X, centre (0, 0, {h}), m = {m} kg,
I = diag{inertia} kg m^2 about its centre, held rigidly {off} m either side of its centre,
each hand pointing down. Home: both arms at the same joint angles (the half-turn symmetry).
"""


def _quat(R: np.ndarray) -> tuple[float, ...]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    return tuple(float(x) for x in q)


def arms() -> list[ArmSpec]:
    """The two arms: ``left`` and ``right``, rigid grasps."""
    common = dict(mjcf=ARM_FILE, sensor_site=SENSOR_SITE, grasp="rigid", q_init=Q_INIT)
    return [
        ArmSpec(name="left", grasp_site="left", base_pos=(-BASE_HALF_DISTANCE, 0.0, 0.0), **common),
        ArmSpec(
            name="right", grasp_site="right", base_pos=(BASE_HALF_DISTANCE, 0.0, 0.0), base_quat=(0, 0, 0, 1), **common
        ),
    ]


def bar() -> ObjectSpec:
    """The bar, its body x along world X at home."""
    return ObjectSpec(
        mass=BAR_MASS,
        inertia=BAR_INERTIA,
        pos=(0.0, 0.0, BAR_HEIGHT),
        shape="capsule",
        size=(BAR_RADIUS, BAR_LENGTH / 2 - BAR_RADIUS),
        shape_quat=(np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0),  # the capsule's z along the bar's x
        sites={
            "left": ((-GRASP_OFFSET, 0.0, 0.0), _quat(R_LEFT)),
            "right": ((GRASP_OFFSET, 0.0, 0.0), _quat(R_HALF_TURN @ R_LEFT)),
        },
    )


def scale() -> ScaleSpec:
    """The scale under the bar's centre."""
    return ScaleSpec(top=(0.0, 0.0, BAR_HEIGHT - BAR_RADIUS - SCALE_GAP), pad_half=SCALE_PAD_HALF)


def scenes() -> dict[str, str]:
    """File name -> MJCF text of the two scenes."""
    facts = dict(h=BAR_HEIGHT, m=BAR_MASS, inertia=tuple(round(x, 9) for x in BAR_INERTIA), off=round(GRASP_OFFSET, 6))
    top = BAR_HEIGHT - BAR_RADIUS - SCALE_GAP
    return {
        "panda_bar.xml": build_scene(
            arms(),
            bar(),
            name="panda_bar",
            comment=HEADER.format(what="Two Pandas holding a bar (free motion).", **facts),
        ),
        "panda_scale.xml": build_scene(
            arms(),
            bar(),
            scale(),
            name="panda_scale",
            comment=HEADER.format(what="Two Pandas pressing the bar on a spring scale.", **facts)
            + f"Scale: dual_bar_scale.xml's spring (2000 N/m, 40 N s/m, 0.2 kg platform), pad top at\n"
            f"z = {top:.3f}, {SCALE_GAP} m below the bar's lowest point at home, narrow along the bar.\n",
        ),
    }


def margins(reach: float = GRASP_REACH, height: float = BAR_HEIGHT, descent: float = DESCENT, steps: int = 11) -> dict:
    """Margins of one arm over a descent of its grasp point (the scene's symmetry makes
    the other arm's the same), each pose solved from the one before (the home from
    :data:`Q_INIT`).

    Returns:
      ``sigma_min``: the smallest singular value over the descent of the 6×7 Jacobian of
      the tool (sensor) frame, rows ``[v / 0.3 m; ω]``; ``limit_rad``: the smallest
      distance of any joint to its limit; ``q_home``.
    """
    from objimp_jax.scenes.builder import solve_home

    m = mujoco.MjModel.from_xml_path(str(ARM_FILE))
    site = m.site(SENSOR_SITE).id
    d = mujoco.MjData(m)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    q, sig, lim, q_home = np.asarray(Q_INIT, float), np.inf, np.inf, None
    for dz in np.linspace(0.0, -descent, steps):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_LEFT, (reach, 0.0, height + dz)
        q, res = solve_home(m, site, T, q)
        if res > 1e-9:
            return dict(sigma_min=0.0, limit_rad=0.0, q_home=None)
        q_home = q if q_home is None else q_home
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        sig = min(sig, np.linalg.svd(np.vstack([jacp / 0.3, jacr]), compute_uv=False)[-1])
        lim = min(lim, float(np.min(np.minimum(q - m.jnt_range[:, 0], m.jnt_range[:, 1] - q))))
    return dict(sigma_min=float(sig), limit_rad=lim, q_home=q_home)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--margins", action="store_true", help="print the placement grid's margins instead")
    args = p.parse_args(argv)
    if args.margins:
        print("reach  height  sigma_min  limit_deg")
        for reach in (0.35, 0.40, 0.45, 0.50, 0.55):
            for height in (0.25, 0.30, 0.35, 0.40, 0.45):
                r = margins(reach, height)
                print(f"{reach:5.2f}  {height:6.2f}  {r['sigma_min']:9.3f}  {np.degrees(r['limit_rad']):9.1f}")
        return
    for name, xml in scenes().items():
        (HERE / name).write_text(xml)
        print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
