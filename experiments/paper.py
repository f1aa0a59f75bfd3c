"""The paper's experiments (section 4), as data: scene, gains, task and duration.

* ``fig4``: the bar descends 0.12 m along Z (figure 4).
* ``fig4-rot``: the bar turns 0.35 rad about the vertical through its centre of mass
  (experiment 1's "rotation about a fixed point").
* ``fig5``: the bar moves down onto a scale and presses on it with 10 N (figure 5).

Beyond the paper: ``fig5-slide`` (fig5, then the contact point C slides along the bar
while it presses: :class:`objimp_jax.tasks.SlidingContactTask`); ``tri-rigid``,
``tri-point``, ``tri-mixed``, ``tri-frictionless`` (three arms lower a plate as in fig4,
with the grasp set of ``scenes/triple_*.xml``); ``tri-frictionless-push`` (the third hand
of tri-frictionless pushes along its contact normal, built up over ``push_ramp``; the law
holds its null-space part, 2/3 of it); ``aloha-descent`` and ``aloha-press`` (ALOHA's two
ViperX 300 s, bounds sized to the arm in :attr:`Experiment.bounds`); ``panda-descent`` and
``panda-press`` (two 7-joint Franka Emika Pandas lower the bar, and press it on a scale with
fig5's 10 N and bounds: the arm module's null-space term holds each arm's self-motion,
``objimp_jax.law.null_space_torque``).

Choices the paper leaves open: a quintic (minimum-jerk) profile after 0.3 s of holding,
then 0.7 s of holding (digest §6.7); the ideal mass ``m_d = 1.0 kg`` (digest §6.4); the
arms' Coulomb friction off (``coulomb_scale = 0``; ``--coulomb 1`` runs it); a crowned
rubber pad on the scale; at non-rigid grasps the internal-force metric splits only the
transmitted components, and a commanded squeeze is judged by its error from the command.
How each was reached, and what was measured on the way: ``docs/experiments.md``.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import jax.numpy as jnp
import numpy as np

from objimp_jax import metrics, params, se3
from objimp_jax.commands import PoseProfile
from objimp_jax.controller import Timing
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import Scene
from objimp_jax.tasks import ContactTask, FreeMotion, SlidingContactTask


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One experiment: which scene, which gains, which task, how long.

    Attributes:
      name: the CLI name.
      scene: scene name.
      kind: ``"free"`` (figure 4 bounds) or ``"contact"`` (figure 5 bounds).
      gains: keyword arguments of :func:`objimp_jax.params.make_gains`.
      duration: s, simulated time.
      move: keyword arguments of the task builder (see :func:`build_task`).
      description: one line for humans.
      coulomb_scale: factor on the arms' Coulomb friction in the plant (and in the
        controller's model); see the module docstring.
      solver: the MJX constraint-solver setting (:data:`objimp_jax.solvers.SOLVERS`): the
        fastest shown by the solver check to agree with MJX's default solver on this
        experiment (BENCHMARKS.md, "Solver settings").
      bounds: the bounds it is held to (:class:`objimp_jax.metrics.Bounds`; the paper's by
        default). A contact experiment's ``force_cmd`` is its move's ``force``.
    """

    name: str
    scene: str
    kind: str
    gains: dict[str, Any]
    duration: float
    move: dict[str, Any]
    description: str
    coulomb_scale: float = 0.0
    solver: str = "default"
    bounds: metrics.Bounds = metrics.PAPER_BOUNDS


PAPER_EXP1_GAINS = dict(kp=(1500.0, 1600.0), kv=20.0, int_kp=0.2, int_ki=0.6, ideal_mass=1.0, ideal_inertia=(1, 1, 1))
PAPER_EXP2_GAINS = dict(
    kp=(1500.0, 2500.0), kv=(18.0, 20.0), int_kp=0.4, int_ki=1.0, ideal_mass=1.0, ideal_inertia=(1, 1, 1)
)

# The ALOHA experiments' bounds (module docstring, "ALOHA"): the descent the paper's; the
# press 5 ± 0.25 N (fig5's ±5 % of its command), the paper's internal force and windows.
ALOHA_DESCENT_BOUNDS = metrics.PAPER_BOUNDS
ALOHA_PRESS_BOUNDS = dataclasses.replace(metrics.PAPER_BOUNDS, force_cmd=5.0, force_tol=0.25)
# The Panda experiments' bounds (scenes/README.md, "Self-motion"): the paper's (descent) and
# fig5's (press), and each arm's self-motion below 0.1 rad/s and its posture error below
# 0.1 rad: with the posture term on, the lab model's worlds keep 8 times inside them; off,
# every world leaves them (by 2 to 10 times) while the bar's bounds still hold.
PANDA_BOUNDS = dataclasses.replace(metrics.PAPER_BOUNDS, self_motion_speed=0.1, posture_err=0.1)

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            name="fig4",
            scene="dual_bar",
            kind="free",
            gains=PAPER_EXP1_GAINS,
            duration=3.0,
            move=dict(dp=(0.0, 0.0, -0.12), angle=0.0, t0=0.3, T=2.0),
            description="the bar descends 0.12 m along Z in 2.0 s (quintic)",
        ),
        Experiment(
            name="fig4-rot",
            scene="dual_bar",
            kind="free",
            gains=PAPER_EXP1_GAINS,
            duration=3.0,
            move=dict(dp=(0.0, 0.0, 0.0), angle=0.35, t0=0.3, T=2.0),
            description="the bar turns 0.35 rad about the vertical through its centre in 2.0 s (quintic)",
        ),
        Experiment(
            name="fig5",
            scene="dual_bar_scale",
            kind="contact",
            gains=PAPER_EXP2_GAINS,
            duration=6.0,
            move=dict(dp=(0.0, 0.0, -0.15), angle=0.0, t0=0.3, T=3.0, force=10.0, detect_force=2.0, ramp=0.5),
            description="the bar moves down onto a scale, detects it and presses with 10 N",
        ),
        # Beyond the paper: the contact point C moves along the object while pressing.
        Experiment(
            name="fig5-slide",
            scene="dual_bar_scale",
            kind="contact",
            gains=PAPER_EXP2_GAINS,
            duration=8.0,
            move=dict(
                dp=(0.0, 0.0, -0.15),
                angle=0.0,
                t0=0.3,
                T=3.0,
                force=10.0,
                detect_force=2.0,
                ramp=0.5,
                slide_dir=(0.0, 1.0, 0.0),
                slide_distance=0.10,
                slide_delay=1.5,
                slide_T=2.0,
            ),
            description="as fig5, then the bar slides 0.10 m along itself over the frictionless pan "
            "while pressing with 10 N (C moves on the bar)",
        ),
        # Beyond the paper: three arms and every grasp type, on figure 4's descent and bounds.
        *(
            Experiment(
                name=f"tri-{kind}",
                scene=f"triple_{kind}",
                kind="free",
                gains=PAPER_EXP1_GAINS,
                duration=3.0,
                move=dict(dp=(0.0, 0.0, -0.12), angle=0.0, t0=0.3, T=2.0),
                description=f"three arms ({what}) lower a plate 0.12 m along Z in 2.0 s (quintic)",
            )
            for kind, what in (
                ("rigid", "three rigid grasps"),
                ("point", "three point contacts with friction"),
                ("mixed", "one rigid grasp, two point contacts"),
                ("frictionless", "two rigid grasps, one frictionless contact"),
            )
        ),
        Experiment(
            name="tri-frictionless-push",
            scene="triple_frictionless",
            kind="free",
            gains=PAPER_EXP1_GAINS,
            duration=3.0,
            move=dict(dp=(0.0, 0.0, -0.12), angle=0.0, t0=0.3, T=2.0, push=5.0, push_ramp=0.2),
            description="as tri-frictionless, with 5 N of commanded push along the frictionless contact's normal "
            "(an internal force: the bound is on its error)",
        ),
        # Beyond the paper: ALOHA's two ViperX 300 s (scenes/aloha_*.xml), sized to the arm.
        Experiment(
            name="aloha-descent",
            scene="aloha_bar",
            kind="free",
            gains=PAPER_EXP1_GAINS,
            duration=3.0,
            move=dict(dp=(0.0, 0.0, -0.10), angle=0.0, t0=0.3, T=2.0),
            description="two ViperX 300 s lower a 0.4 kg bar 0.10 m along Z in 2.0 s (quintic)",
            bounds=ALOHA_DESCENT_BOUNDS,
        ),
        # Beyond the paper: two 7-joint Pandas (scenes/panda_bar.xml), the paper's bounds and a
        # bound on each arm's self-motion.
        Experiment(
            name="panda-descent",
            scene="panda_bar",
            kind="free",
            gains=PAPER_EXP1_GAINS,
            duration=3.0,
            move=dict(dp=(0.0, 0.0, -0.10), angle=0.0, t0=0.3, T=2.0),
            description="two 7-joint Franka Emika Pandas lower a 0.4 kg bar 0.10 m along Z in 2.0 s (quintic)",
            bounds=PANDA_BOUNDS,
        ),
        Experiment(
            name="panda-press",
            scene="panda_scale",
            kind="contact",
            gains=PAPER_EXP2_GAINS,
            duration=6.0,
            # fig5's timing: 0.06 m commanded in 3.0 s onto the pad 0.05 m below, contact near 2.39 s
            move=dict(dp=(0.0, 0.0, -0.06), angle=0.0, t0=0.3, T=3.0, force=10.0, detect_force=2.0, ramp=0.5),
            description="two 7-joint Pandas move the bar down onto a scale, detect it and press with 10 N",
            bounds=PANDA_BOUNDS,
        ),
        Experiment(
            name="aloha-press",
            scene="aloha_scale",
            kind="contact",
            gains=PAPER_EXP2_GAINS,
            duration=5.0,
            move=dict(dp=(0.0, 0.0, -0.07), angle=0.0, t0=0.3, T=2.0, force=5.0, detect_force=1.0, ramp=0.5),
            description="two ViperX 300 s move the bar down onto a scale, detect it and press with 5 N",
            bounds=ALOHA_PRESS_BOUNDS,
        ),
    )
}


# Each experiment's solver setting (objimp_jax.solvers): the cheapest that the solver check
# (objimp bench --solver-check; benchmarks/results/*solver-check*.json, BENCHMARKS.md "Solver
# settings") showed to agree with MJX's default solver on it. tests/test_solvers.py holds
# this table to the committed check.
SOLVER_SETTINGS: dict[str, str] = {
    "fig4": "newton1",
    "fig4-rot": "newton1",
    "tri-rigid": "newton1",
    "tri-point": "newton1",
    "tri-mixed": "newton1",
    "tri-frictionless": "newton1",
    "tri-frictionless-push": "newton1",
    "aloha-descent": "newton1",
}
EXPERIMENTS = {n: dataclasses.replace(e, solver=SOLVER_SETTINGS.get(n, e.solver)) for n, e in EXPERIMENTS.items()}

# The paper's own experiments: what ``objimp reproduce`` runs when no name is given. The
# others are this project's extensions (run them by name).
PAPER = ("fig4", "fig4-rot", "fig5")


def get(name: str) -> Experiment:
    """The experiment called ``name``; an unknown name is a one-line error."""
    if name not in EXPERIMENTS:
        raise ObjimpError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


# Gains tuned by ``objimp tune`` and shipped beside the configs (``objimp reproduce NAME
# --gains tuned``; experiments/configs/README.md says how each was tuned and what it passes).
TUNED = "tuned"
TUNED_GAINS: dict[str, str] = {
    "fig4": "tuned_fig4.toml",
    "aloha-descent": "tuned_aloha_descent.toml",
    "aloha-press": "tuned_aloha_press.toml",
}


def tuned_gains_file(name: str) -> pathlib.Path:
    """The shipped tuned gains of experiment ``name`` (a gains file, ``[gains]`` table).

    Raises:
      ObjimpError: an unknown experiment, or one no tuned gains ship for.
    """
    get(name)
    if name not in TUNED_GAINS:
        raise ObjimpError(
            f"no tuned gains ship for {name!r} (they do for {', '.join(sorted(TUNED_GAINS))}): pass a gains file, "
            "such as the tuned_gains.toml objimp tune writes"
        )
    return pathlib.Path(__file__).resolve().parent / "configs" / TUNED_GAINS[name]


# Other scenes an experiment may run on (``objimp reproduce NAME --scene SCENE``): fig5's
# scale before its pad was crowned and made of rubber (scenes/dual_bar_scale.xml says why).
OTHER_SCENES: dict[str, tuple[str, ...]] = {
    "fig5": ("dual_bar_scale_hard_pad",),
    "fig5-slide": ("dual_bar_scale_hard_pad",),
}


def on_scene(exp: Experiment, scene: str) -> Experiment:
    """``exp`` on ``scene``, its own or one of :data:`OTHER_SCENES`.

    Raises:
      ObjimpError: any other scene.
    """
    if scene == exp.scene:
        return exp
    others = OTHER_SCENES.get(exp.name, ())
    if scene not in others:
        known = ", ".join((exp.scene, *others))
        raise ObjimpError(f"--scene: {exp.name} runs on {known}, not {scene!r}")
    return dataclasses.replace(exp, scene=scene)


def force_judged(exp: Experiment) -> Experiment:
    """``exp`` with bounds that judge the force its move commands: a contact experiment
    whose ``force`` was changed (by a config or the API) gets ``bounds.force_cmd`` set to
    it (the tolerance kept); any other is returned as it is."""
    if exp.kind != "contact" or float(exp.move["force"]) == exp.bounds.force_cmd:
        return exp
    return dataclasses.replace(exp, bounds=dataclasses.replace(exp.bounds, force_cmd=float(exp.move["force"])))


def make_gains(exp: Experiment, scene: Scene, **overrides: Any) -> params.Gains:
    """The experiment's gains on the scene's grasp set with ``overrides`` on top (gains, or
    ``dtype``: :func:`objimp_jax.params.make_gains` and its defaults)."""
    return params.make_gains(scene.nominal.grasps, **{**exp.gains, **overrides})


def build_task(
    exp: Experiment, scene: Scene, dtype: Any = jnp.float32
) -> FreeMotion | ContactTask | SlidingContactTask:
    """The experiment's task, starting from the scene's home pose of the object."""
    a = scene.obj_qpos_adr
    p0 = np.asarray(scene.home_qpos[a : a + 3])
    R0 = np.asarray(se3.quat_to_rot(jnp.asarray(scene.home_qpos[a + 3 : a + 7])))
    mv = exp.move
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    profile = PoseProfile(
        R0=f(R0), p0=f(p0), dp=f(mv["dp"]), axis=f([0.0, 0.0, 1.0]), angle=f(mv["angle"]), pivot=f(p0),
        t0=f(mv["t0"]), duration=f(mv["T"]),
    )  # fmt: skip
    f_int = jnp.asarray(push_command(scene, mv.get("push", 0.0)), dtype)
    f_int_ramp = f(mv.get("push_ramp", 0.0))
    if exp.kind == "free":
        return FreeMotion(profile=profile, r_obj_contact=jnp.zeros(3, dtype), f_int_d=f_int, f_int_ramp=f_int_ramp)
    bottom = _object_bottom(scene)
    contact = ContactTask(
        profile=profile, r_contact=f([0.0, 0.0, -bottom]), press_dir=f([0.0, 0.0, 1.0]), force=f(mv["force"]),
        detect_force=f(mv["detect_force"]), detect_after=f(mv["t0"]), ramp=f(mv["ramp"]), f_int_d=f_int,
        f_int_ramp=f_int_ramp,
    )  # fmt: skip
    if "slide_distance" not in mv:
        return contact
    return SlidingContactTask(
        contact=contact, slide_dir=f(mv["slide_dir"]), slide_distance=f(mv["slide_distance"]),
        slide_delay=f(mv["slide_delay"]), slide_duration=f(mv["slide_T"]),
    )  # fmt: skip


def push_command(scene: Scene, push: float) -> np.ndarray:
    """(d,) commanded internal components: ``push`` newtons along the normal of every
    frictionless contact (the hand pushing on the object), zero elsewhere. The law acts on
    its null-space part, so the rest of the grasp set holds against the push."""
    f = np.zeros(scene.nominal.grasps.d)
    ends = np.cumsum(scene.nominal.grasps.dims)
    for kind, end in zip(scene.nominal.grasps.kinds, ends, strict=True):
        if kind == "frictionless":
            f[end - 1] = push
    return f


def _object_bottom(scene: Scene) -> float:
    """Distance from the object's centre to the lowest point of its collision geometry."""
    import mujoco

    m = scene.model
    lows = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != scene.obj_body or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_BOX):
            lows.append(float(m.geom_size[g][2]) - float(m.geom_pos[g][2]))
        elif int(m.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
            lows.append(float(m.geom_size[g][0]) - float(m.geom_pos[g][2]))
    if not lows:
        raise ObjimpError(f"scene {scene.name!r}: the object has no collision geometry to touch the scale with")
    return max(lows)


def timing_for(_: Experiment) -> Timing:
    """The paper's periods: object module 2.2 ms, arm modules 1.7 ms (at a 0.1 ms step)."""
    return Timing(object_every=22, arm_every=17)
