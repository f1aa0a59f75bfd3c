"""The paper's experiments (section 4), as data: scene, gains, task and duration.

* ``fig4``: the bar descends 0.12 m along Z (figure 4).
* ``fig4-rot``: the bar turns 0.35 rad about the vertical through its centre of mass
  (experiment 1's "rotation about a fixed point").
* ``fig5``: the bar moves down onto a scale and presses on it with 10 N (figure 5).

Beyond the paper (same gains and bounds):

* ``fig5-slide``: fig5, then, 1.5 s after contact, the bar slides 0.10 m along itself over
  the (frictionless) pan in 2.0 s while it keeps pressing: the contact point C moves on
  the bar on-line (:class:`objimp_jax.tasks.SlidingContactTask`).
* ``tri-rigid``, ``tri-point``, ``tri-mixed``, ``tri-frictionless``: three arms lower a
  plate 0.12 m as in fig4, with three rigid grasps, three point contacts with friction,
  one rigid and two point contacts, and two rigid grasps plus a frictionless push
  (``scenes/triple_*.xml``; the grasp set comes from the scene, ``f_int_d = 0``).
* ``tri-frictionless-push``: tri-frictionless with the third hand commanded to push with
  5 N along its contact normal, built up over the first 0.2 s (quintic, ``push_ramp``;
  the descent starts at 0.3 s): an internal force, held by the two rigid grasps. The law
  acts on its null-space part: by the symmetry of the three grasps (120° apart, the push
  through the centre) the pseudo-inverse spreads a net 5 N over the three force-carrying
  grasps equally, so the hand keeps 2/3 of it, 10/3 N, and each rigid hand holds 5/3 N
  against it. The ±1 N bound applies to the internal force's error from that command.

Internal force at non-rigid grasps. Over all six axes of every hand, the split of the
hands' wrenches into manipulating and internal parts would count as "internal" the load
the other hands carry for a grasp that cannot push in some direction: in tri-frictionless
the frictionless hand carries no weight, and that split reads about m g / 3 = 2.45 N along
Z although the hands squeeze nothing. ``objimp_jax.metrics`` is therefore given the scene's
grasp set and, where a grasp is not rigid, splits only the transmitted components (the
quantity the law controls). Where an internal force is commanded, the metric is the split
of the true wrenches minus the commanded ones (``Record.grasp_wrench_cmd_w``): the error
from the command, for every grasp type; where none is (every other experiment), nothing
changes.

The squeeze through the frictionless contact, and why it once swung. The push used to
swing between about 0.1 and 7 N around its 3.3 N command at 4–5 Hz, with the paper's
internal-force PI and with the PI off alike. The cause was the plant, not the law: MuJoCo
regularises the connect that holds hand c on its slider by the bodies' inverse inertia at
``qpos0``, and the bare 0.01 g slider's, 6.7e4 1/kg along its slides, made that
regularisation 460 times the mobility along the contact normal (R = 673 against
A = 1.46 1/kg). The connect was then a spring of 370–3800 N/m with about 1.5 N s/m of
damping along the normal; the hand went up to 1.9 mm into the plate and back. The law was
cleared by its own knobs: null-space damping ``A_Id`` from 0 to 80 1/s, the internal-force
PI on or off, either estimate of eq. 9 and both modules at every physics step left the
swing unchanged (the law's projector gives the hand 2/3 of the push, the value above). The
slides now carry an armature of 0.05 kg (sliding inertia only), R is 0.12 A, and the push
settles: within 0.05 N of 10/3 N after the ramp, on both engines. ``load_scene`` refuses a
slider whose connect is that soft (``scenes/README.md``). The ramp is needed because
MuJoCo's equalities are soft at zero violation: a push stepped at t = 0 reads 2.0 N on the
first tick (the first-sample error, 1.3 N, would fail the bound); built up over 0.2 s, the
largest error is the start-up transient every three-arm run has (0.5 N at t = 0 here and
in tri-frictionless, 0.3 N in tri-rigid: the four passes of ``rollout.prime`` leave about
1 N of error in the external-force estimate, each pass multiplying it by about −0.7 in the
three-arm scenes, by −0.5 in fig4).

Trajectories (digest §6.7): a quintic (minimum-jerk) blend, starting after 0.3 s of
holding still and lasting 2.0 s (fig4, fig4-rot; peak speed 0.11 m/s and 0.33 rad/s),
then 0.7 s of holding. The paper gives neither profile nor duration.

Joint friction. The plant's arms have the toolbox's viscous friction; their Coulomb
friction (MuJoCo ``frictionloss``) is off in the reproductions (``coulomb_scale = 0``).
Eq. 16 has no friction term, the controller compensates its nominal friction model at the
measured velocity, and with the toolbox's full Coulomb friction static friction locks the
squeeze that builds up while the arms start and stop: the internal force then exceeds
the paper's ±1 N bound, which the paper's internal-force PI gains (0.2, 0.6) cannot undo
within the run. ``objimp reproduce --coulomb 1`` runs that case.

Ideal mass (digest §6.4): ``m_d = 1.0 kg`` as quoted by the paper (the real bar has 0.5 kg).

The scale (fig5, fig5-slide). The paper names the environment, a scale, and nothing of
it; the law's point C is a point. ``scenes/dual_bar_scale.xml`` gives the scale a crowned
rubber pad: one contact point under the bar, about 1 mm of deflection at 10 N. On the flat
steel-stiff pad it had before (``dual_bar_scale_hard_pad``: ``--scene``, :data:`OTHER_SCENES`)
the bar's impact drives 2.1 N of internal force along the bar through the arms' own
inertia for a few ms, more than the paper's ±1 N "as in experiment 1"; the pad's
stiffness and the approach speed set that peak, the law's choices hardly move it
(BENCHMARKS.md, "The impact on the scale").

ALOHA (beyond the paper): ALOHA's two ViperX 300 s holding a 0.4 kg bar by rigid grasps
(``scenes/aloha_bar.xml``, ``aloha_scale.xml``; ``scenes/README.md``), the arms' model
computed by MJX from their MJCF. Sized to the arm, bounds stated here and held by
:attr:`Experiment.bounds`:

* ``aloha-descent``: fig4's profile (0.3 s hold, 2.0 s quintic, 0.7 s hold) over 0.10 m,
  the descent the arms were placed for (the grasp 0.30 m from each waist axis, the bar
  from 0.20 m down to 0.10 m above the table; smallest singular value of the wrist
  Jacobian 0.58, joints at least 45° from their limits over it); peak speed 0.094 m/s.
  Bounds: the paper's, 1 mm on every axis, ±1 N and ±1 N·m of internal wrench: the arm
  meets them (each arm carries 1.96 N of the bar, the paper's PUMAs 2.45 N).
* ``aloha-press``: fig5's approach and rule on the scale 0.05 m under the bar: 0.07 m down
  in 2.0 s from t = 0.3 s, contact declared at 1 N of estimated external force (fig5's
  fifth of the command), then 5 N along Z built up over 0.5 s and held to t = 5 s.
  5 N, not fig5's 10 N: the arms are rated 0.75 kg each, and with the 0.4 kg bar a 5 N
  press loads each with (0.4 g + 5) / 2 = 4.5 N (0.45 kg), leaving a third of the rating
  for the internal force and the accelerations (10 N would take 7 N, 0.71 kg, at the
  rating). Bounds: the scale within 5 ± 0.25 N from 1 s after the first contact (fig5's
  ±5 % of the command), internal force within ±1 N over the whole run, the impact on the
  scale included (as fig5's, :func:`objimp_jax.metrics.contact_metrics`), and at least
  2 s of pressing after the first contact (fig5's).

The squeeze on ALOHA lies along world X, the line joining the grasps (the PUMA scenes'
is world Y): ``int_force_grasp_line_max_N`` reads it there, ``int_force_y_max_N`` world Y
(:mod:`objimp_jax.metrics`). The gains start from the paper's (``PAPER_EXP1_GAINS``,
``PAPER_EXP2_GAINS``), with which both pass their bounds on MJX (float64, nominal world);
``experiments/configs/tune_aloha_*.toml`` tune them (``objimp reproduce aloha-descent
--gains out/tune/tuned_gains.toml``); both experiments' tuned gains ship (:data:`TUNED_GAINS`,
``--gains tuned``). aloha-press runs on MJX's default solver (the solver check's choice):
one Newton step agrees on the nominal world, but is another plant at the impact on the
scale once the world is perturbed (BENCHMARKS.md, "Solver settings"). As in the paper's
experiments the arms'
Coulomb friction is off (``coulomb_scale = 0``; ``--coulomb 1`` keeps the identified
friction of the shoulder and elbow).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import jax.numpy as jnp
import numpy as np

from objimp_jax import metrics, params, se3
from objimp_jax.commands import PoseProfile
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import Scene
from objimp_jax.rollout import Timing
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
TUNED_GAINS: dict[str, str] = {"aloha-descent": "tuned_aloha_descent.toml", "aloha-press": "tuned_aloha_press.toml"}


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


def make_gains(exp: Experiment, scene: Scene, dtype: Any = jnp.float32, **overrides: Any) -> params.Gains:
    return params.make_gains(scene.grasps, dtype=dtype, **{**exp.gains, **overrides})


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
    f = np.zeros(scene.grasps.d)
    ends = np.cumsum(scene.grasps.dims)
    for kind, end in zip(scene.grasps.kinds, ends, strict=True):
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
