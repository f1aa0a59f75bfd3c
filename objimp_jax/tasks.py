"""Tasks: what the object is commanded to do, as a pure function of time and of what the
controller has seen (the contact switch of experiment 2 depends on the force estimate).

Every task follows :class:`Task`: ``init_state()``, ``command(state, t, obs) -> (Command,
state)``, where ``obs`` is a :class:`TaskObservation` of the current cycle, and
``in_contact(state)``. :class:`FreeMotion` is
experiment 1, :class:`ContactTask` experiment 2, :class:`SlidingContactTask` experiment 2
with the contact point C moving along the object while pressing.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax.numpy as jnp
from jax import Array

from objimp_jax._pytree import pytree_dataclass
from objimp_jax.commands import PoseProfile, pose_twist_accel, quintic
from objimp_jax.law import Command


@pytree_dataclass
class TaskObservation:
    """What a task may look at.

    Attributes:
      R_world_obj: (3, 3) measured object orientation.
      p_world_obj: (3,) measured object centre of mass, m.
      F_ext_world: (6,) the controller's last external-wrench estimate (environment on the
        object), world axes, about the centre of mass.
    """

    R_world_obj: Array
    p_world_obj: Array
    F_ext_world: Array


class Task(Protocol):
    """What the closed loop asks of a task (a pytree: its arrays may be traced)."""

    def init_state(self) -> Any:
        """The task's state before the first object tick."""

    def command(self, state: Any, t: Array, obs: TaskObservation) -> tuple[Command, Any]:
        """The object's command at time ``t`` and the task's next state."""

    def in_contact(self, state: Any) -> Array:
        """() bool: whether the task has switched to its contact phase."""


def internal_command(f_int_d: Array, ramp: Array, t: Array) -> Array:
    """The commanded internal grasp components at ``t``: ``f_int_d`` (d,) built up from zero
    at t = 0 over ``ramp`` s (quintic), or held from t = 0 on where ``ramp`` is 0.

    A squeeze is built up, not stepped: MuJoCo's equalities are soft at zero violation
    (impedance 0.99), so at the first instant a stepped constraint force is only partly
    there, most for the frictionless contact's connect (``docs/experiments.md``).
    """
    on = ramp > 0
    return jnp.where(on, quintic(t / jnp.where(on, ramp, 1.0)), 1.0) * f_int_d


@pytree_dataclass
class FreeMotion:
    """Experiment 1: follow a pose profile of C, no external force; the internal force
    ``f_int_d`` (zero in the paper), built up over ``f_int_ramp``.

    Attributes:
      profile: the commanded pose of C.
      r_obj_contact: (3,) the point C in the object frame (zero: the centre of mass).
      f_int_d: (d,) commanded internal grasp components.
      f_int_ramp: () s, the time over which ``f_int_d`` builds up from t = 0
        (:func:`internal_command`; 0: from t = 0 on).
    """

    profile: PoseProfile
    r_obj_contact: Array
    f_int_d: Array
    f_int_ramp: Array

    def init_state(self) -> Array:
        return jnp.zeros((), self.r_obj_contact.dtype)

    def command(self, state: Array, t: Array, obs: TaskObservation) -> tuple[Command, Array]:
        del obs
        R, p, V, A = pose_twist_accel(self.profile, t)
        zero = jnp.zeros(6, V.dtype)
        f_int = internal_command(self.f_int_d, self.f_int_ramp, t)
        return Command(R_d=R, p_d=p, V_d=V, A_d=A, F_d=zero, f_int_d=f_int, r_obj_contact=self.r_obj_contact), state

    def in_contact(self, state: Array) -> Array:
        """Never: free motion has no contact phase."""
        del state
        return jnp.zeros((), bool)


@pytree_dataclass
class ContactState:
    """Memory of :class:`ContactTask`: whether and when contact was detected, and where."""

    in_contact: Array
    t_contact: Array
    p_latch: Array
    R_latch: Array


@pytree_dataclass
class ContactTask:
    """Experiment 2: approach along a profile, detect the environment, then press on it.

    Rule (digest §6.8): contact is declared at the first cycle where the estimated external
    force along ``press_dir`` (the direction in which the environment pushes back, world)
    exceeds ``detect_force``, once ``t ≥ detect_after`` (the start-up transient of the
    estimate is not a contact). From then on the target point is C (``r_contact``, on the
    object's surface), the position command is latched at C's measured position at that
    instant (the detected environment position) in the directions across ``press_dir``
    and follows C's measured position along it (the environment's position, as it yields),
    so that the stiffness does not fight the commanded force; the velocity command is zero
    and the commanded external force ramps from 0 to ``force`` along ``press_dir`` over
    ``ramp`` s. Along ``press_dir`` the object then obeys ``m ẍ + K_v ẋ = F_ext − F_d``.

    Attributes:
      profile: commanded pose of the centre of mass before contact.
      r_contact: (3,) the point C in the object frame after contact.
      press_dir: (3,) unit direction of the environment's reaction on the object (world).
      force: () N, commanded reaction magnitude.
      detect_force: () N, detection threshold.
      detect_after: () s, detection is armed from this time on.
      ramp: () s, force ramp duration.
      f_int_d: (d,) commanded internal grasp components.
      f_int_ramp: () s, as :class:`FreeMotion`'s.
    """

    profile: PoseProfile
    r_contact: Array
    press_dir: Array
    force: Array
    detect_force: Array
    detect_after: Array
    ramp: Array
    f_int_d: Array
    f_int_ramp: Array

    def init_state(self) -> ContactState:
        dtype = self.force.dtype
        return ContactState(
            in_contact=jnp.zeros((), bool),
            t_contact=jnp.asarray(jnp.inf, dtype),
            p_latch=jnp.zeros(3, dtype),
            R_latch=jnp.eye(3, dtype=dtype),
        )

    def in_contact(self, state: ContactState) -> Array:
        """Whether the contact has been detected (and the force command latched)."""
        return state.in_contact

    def command(self, state: ContactState, t: Array, obs: TaskObservation) -> tuple[Command, ContactState]:
        R, p, V, A = pose_twist_accel(self.profile, t)
        armed = jnp.logical_and(~state.in_contact, t >= self.detect_after)
        detected = jnp.logical_and(armed, self.press_dir @ obs.F_ext_world[:3] > self.detect_force)
        p_c_now = obs.p_world_obj + obs.R_world_obj @ self.r_contact
        state = ContactState(
            in_contact=state.in_contact | detected,
            t_contact=jnp.where(detected, t, state.t_contact),
            p_latch=jnp.where(detected, p_c_now, state.p_latch),
            R_latch=jnp.where(detected, R, state.R_latch),
        )
        c = state.in_contact
        zero = jnp.zeros(6, V.dtype)
        s = quintic(jnp.where(c, (t - state.t_contact) / self.ramp, 0.0))
        F_d = jnp.concatenate([s * self.force * self.press_dir, jnp.zeros(3, V.dtype)])
        n = self.press_dir
        p_contact = state.p_latch + n * (n @ (p_c_now - state.p_latch))
        cmd = Command(
            R_d=jnp.where(c, state.R_latch, R),
            p_d=jnp.where(c, p_contact, p),
            V_d=jnp.where(c, zero, V),
            A_d=jnp.where(c, zero, A),
            F_d=jnp.where(c, F_d, zero),
            f_int_d=internal_command(self.f_int_d, self.f_int_ramp, t),
            r_obj_contact=jnp.where(c, self.r_contact, jnp.zeros_like(self.r_contact)),
        )
        return cmd, state


def _quintic_rates(s: Array) -> tuple[Array, Array, Array]:
    """The quintic blend and its first two derivatives with respect to ``s`` (clipped to
    [0, 1]; both derivatives vanish at the ends, so the clipped form is exact outside)."""
    s = jnp.clip(s, 0.0, 1.0)
    return quintic(s), 30.0 * s**2 * (1.0 - s) ** 2, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)


@pytree_dataclass
class SlidingContactTask:
    """Experiment 2 with a sliding contact: after pressing, the point C moves along the object.

    The law allows the target point C to change on-line (digest §1). Here the object is
    pressed on the environment as by ``contact`` (a :class:`ContactTask`); from
    ``slide_delay`` s after contact was detected, the contact point moves on the object by
    ``slide_distance`` along ``slide_dir`` (object frame) over ``slide_duration`` s
    (quintic), ``r(t) = r_contact + D s(t) slide_dir``, while C stays where the environment
    is: the object slides under it. So the command of C keeps its position (latched across
    the pressing direction, following the environment along it) and its commanded body
    twist is the sliding material velocity, ``V_d = [−D ṡ slide_dir; 0]``,
    ``V̇_d = [−D s̈ slide_dir; 0]`` (the orientation is held, so body and object axes agree).
    The commanded force is unchanged: the force loop has to hold it while C moves.

    Attributes:
      contact: the pressing task (profile, C at contact, force, detection rule).
      slide_dir: (3,) unit direction of the sliding in the object frame.
      slide_distance: () m, how far C moves along the object.
      slide_delay: () s, from contact detection to the start of the slide.
      slide_duration: () s.
    """

    contact: ContactTask
    slide_dir: Array
    slide_distance: Array
    slide_delay: Array
    slide_duration: Array

    def init_state(self) -> ContactState:
        return self.contact.init_state()

    def contact_offset(self, state: ContactState, t: Array) -> tuple[Array, Array, Array]:
        """C's displacement on the object at ``t`` (object frame), with its first two time
        derivatives: (3,) each; zero before contact (``t_contact`` is infinite then)."""
        u = (t - state.t_contact - self.slide_delay) / self.slide_duration
        u = jnp.where(jnp.isfinite(u), u, 0.0)
        s, ds, dds = _quintic_rates(u)
        D = self.slide_distance * self.slide_dir
        return s * D, ds * D / self.slide_duration, dds * D / self.slide_duration**2

    def in_contact(self, state: ContactState) -> Array:
        """Whether the contact has been detected (and the force command latched)."""
        return state.in_contact

    def command(self, state: ContactState, t: Array, obs: TaskObservation) -> tuple[Command, ContactState]:
        # The slide starts slide_delay after detection, so the state before this cycle's
        # detection update gives the same offset (zero at the detection cycle itself).
        off, v, a = self.contact_offset(state, t)
        task = self.contact.replace(r_contact=self.contact.r_contact + off)
        cmd, state = task.command(state, t, obs)
        c = state.in_contact
        z3 = jnp.zeros(3, v.dtype)
        cmd = cmd.replace(
            V_d=jnp.where(c, jnp.concatenate([-v, z3]), cmd.V_d),
            A_d=jnp.where(c, jnp.concatenate([-a, z3]), cmd.A_d),
        )
        return cmd, state


def com_command(cmd: Command) -> tuple[Array, Array]:
    """The commanded pose of the centre of mass implied by a command of C: ``(R_d, p_d − R_d r)``."""
    return cmd.R_d, cmd.p_d - cmd.R_d @ cmd.r_obj_contact
