"""The object-impedance coordination law: the object module (eq. 11–15) and the arm module (eq. 16).

The object module runs once per object period for the whole grasp set; the arm module
runs once per arm period for each arm (``jax.vmap`` over arms). Both are pure functions
of one world.

Choices the paper leaves open (digest §6), made here and tested in ``tests/test_law.py``:

1. **Restoring stiffness.** δ (eq. 13) is *desired minus actual*; eq. 14 written literally
   (``− K_p δ``) would push the object away from its target. We use
   ``F_imp = I_od V̇_cmd − K_v (V_pc − V_cmd) + K_p δ``, the restoring sign
   (``test_target_impedance_second_order_response``).
2. **Frames.** Every twist and wrench is a body quantity (``objimp_jax.se3``); the maps of
   ``objimp_jax.grasp`` are checked by power conservation and duality
   (``tests/test_grasp.py``), not by the paper's subscripts.
3. **Gravity** enters eq. 7/9 in the object's axes, ``R_poᵀ g``.
4. **Ideal mass** ``m`` of eq. 11 is ``Gains.ideal_mass``, its own parameter; the nominal
   object mass is used only where the real object's dynamics appear (eq. 8/9, 15).
5. **Load distribution.** Eq. 15 is solved over the ``d`` transmitted grasp components ``f``
   (``F = W_S f``, ``F_w = W_h S f``) with ``Q = diag(q_weights)``: ``f = W_S^{Q+} F +
   N f_int``, ``N = I − W_S^{Q+} W_S``. For rigid grasps with the sensor at the grasp
   frame this is eq. 15 as printed; in general it keeps every commanded wrist wrench
   transmittable by its grasp, and ``W_SSH W_h S N f_int = W_S N f_int = 0`` for any ``Q``.
6. **Internal force measurement.** The measured wrist wrenches are taken to the grasp
   frames and their transmitted components ``f_meas = Sᵀ W_h⁻¹ F_w`` split the same way:
   the internal part is ``N f_meas``, in grasp-frame axes (for the bar of experiment 1,
   the grasp frames' axes are the bar's, so "along Y" is along the bar). The PI acts on
   ``N (f_int_d − f_meas)`` with a clamped integral (anti-windup).
7. **External-force estimate** (eq. 9): ``F_ext = I_O a + Q_O − W_SSH F_w`` with ``a`` the
   commanded acceleration (``fext_mode="commanded"``) or last cycle's ideal acceleration
   (``"ideal"``, kept in the controller state). An optional first-order low-pass
   (``Gains.fext_filter_tau``, default 0 = none, the paper's law) exists for noisy sensors;
   on stiff contact it adds lag and destabilises the force loop.
8. **A_Id** (eq. 12, non-rigid grasps only) damps the hands' free motion relative to the
   object: ``A_Id = −null_damping · (W_hᵀ V_h − Wᵀ V_o)``; ``N_S`` removes it wherever the
   grasp constrains the motion, so it has no say along a frictionless contact's normal
   (``docs/experiments.md``, "The squeeze through the frictionless contact").
9. The command twist and acceleration are compared with the actual twist component by
   component, as in eq. 14 (the paper's small-error form).

Baselines. ``Gains.variant`` (static) replaces the object module by one of the controllers
the paper argues against, in the same closed loop: the arm module (eq. 16), the sensing and
the rollout are unchanged, so each variant only changes what the arms are asked for.

* ``"object_impedance"``: this law (the default).
* ``"symmetric"`` (Uchiyama and Dauchez style): kinematic coordination plus a PD wrench on
  the pose error with gravity compensation, equal split, no object dynamics.
* ``"master_slave"``: arm 0 position-controlled along the commanded trajectory, the others
  force-controlled towards their equal share of the static load.
* ``"no_distribution"`` (Schneider and Cannon style): this law with ``Q = I`` and the
  contact point taken at the centre of mass.

Their exact formulations are in the docstrings of ``_symmetric_module``,
``_master_slave_module`` and ``_without_distribution_and_contact_point``. This law without
its internal-force PI (``int_kp = int_ki = 0``) and with ``Q = I`` or a non-uniform ``Q``
are gain settings, not variants.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import arm as arm_model
from objimp_jax import objects, se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.grasp import (
    GraspSet,
    grasp_matrix,
    hand_map,
    hand_map_inv,
    null_projector,
    weighted_pinv,
)
from objimp_jax.objects import ObjectParams
from objimp_jax.params import (
    FEXT_COMMANDED,
    VARIANT_MASTER_SLAVE,
    VARIANT_NO_DISTRIBUTION,
    VARIANT_PER_WORLD,
    VARIANT_SYMMETRIC,
    VARIANTS,
    Gains,
)


@pytree_dataclass
class Command:
    """What the object should do, at one instant.

    Attributes:
      R_d: (3, 3) desired orientation of frame C (= the object's) in the world.
      p_d: (3,) desired position of the point C in the world, m.
      V_d: (6,) desired body twist of C.
      A_d: (6,) its time derivative (``V̇_cmd``).
      F_d: (6,) desired wrench of the environment on the object, world axes, about C.
      f_int_d: (d,) desired internal grasp components (only their null-space part acts).
      r_obj_contact: (3,) the target point C in the object frame (may change on-line).
    """

    R_d: Array
    p_d: Array
    V_d: Array
    A_d: Array
    F_d: Array
    f_int_d: Array
    r_obj_contact: Array


@pytree_dataclass
class Measurement:
    """What the object module reads, at one instant.

    Attributes:
      R_world_obj: (3, 3) object orientation.
      p_world_obj: (3,) object centre of mass, m.
      V_obj: (6,) body twist of the object at its centre of mass.
      R_world_wrist: (k, 3, 3) wrist (sensor) frame orientations.
      p_world_wrist: (k, 3) wrist frame positions.
      V_wrist: (k, 6) body twists of the wrist frames.
      F_wrist: (k, 6) measured wrench of each hand on the object, wrist axes, about the
        wrist origin.
    """

    R_world_obj: Array
    p_world_obj: Array
    V_obj: Array
    R_world_wrist: Array
    p_world_wrist: Array
    V_wrist: Array
    F_wrist: Array


@pytree_dataclass
class ObjectState:
    """The object module's memory between cycles.

    Attributes:
      int_integral: (d,) integral of the internal-force error (clamped).
      acc_prev: (6,) last cycle's ideal acceleration ``V̇_pc`` (for ``fext_mode="ideal"``).
      fext_filtered: (6,) the low-pass filtered external-force estimate (body, at O).
    """

    int_integral: Array
    acc_prev: Array
    fext_filtered: Array


@pytree_dataclass
class ObjectOutput:
    """Everything the object module computes in one cycle.

    Attributes:
      Vdot_wrist_d: (k, 6) desired body accelerations of the wrists (eq. 12).
      F_wrist_d: (k, 6) desired wrench of each hand on the object, wrist axes (eq. 15).
      Vdot_c_d: (6,) the ideal object's acceleration at C (eq. 11 solved).
      F_imp: (6,) impedance wrench (eq. 14), body axes at C.
      delta: (6,) pose error (eq. 13), body axes at C.
      F_ext_hat: (6,) estimated environment wrench on the object, body axes at O (eq. 9).
      F_net_d: (6,) net wrench the hands should apply, body axes at O.
      f_meas: (d,) measured transmitted grasp components.
      f_int_meas: (d,) their internal (null-space) part.
    """

    Vdot_wrist_d: Array
    F_wrist_d: Array
    Vdot_c_d: Array
    F_imp: Array
    delta: Array
    F_ext_hat: Array
    F_net_d: Array
    f_meas: Array
    f_int_meas: Array


def init_object_state(grasps: GraspSet, dtype=jnp.float32) -> ObjectState:
    """Zero integral and zero previous acceleration."""
    return ObjectState(
        int_integral=jnp.zeros(grasps.d, dtype), acc_prev=jnp.zeros(6, dtype), fext_filtered=jnp.zeros(6, dtype)
    )


@pytree_dataclass
class LawModel:
    """What the object module knows besides its inputs: its gains and the controller's nominal models.

    Attributes:
      gains: the law's gains (``gains.variant`` is static: it picks the module at trace time;
        with ``"per_world"`` the traced ``gains.variant_index`` picks it, through ``lax.switch``).
      obj: the controller's nominal object (mass, inertia about O).
      grasps: grasp set (grasp frames fixed on the object, nominal).
      g_world: (3,) gravity in the world, m/s².
      dt: () the module's period, s (integrates the internal-force PI).
    """

    gains: Gains
    obj: ObjectParams
    grasps: GraspSet
    g_world: Array
    dt: Array | float


def ideal_inertia_matrix(gains: Gains) -> Array:
    """``I_od = diag(m I_3, I_d)`` (6, 6) of the target impedance, eq. 11."""
    return objects.inertia_at_com(gains.ideal_mass, gains.ideal_inertia)


def ideal_bias(gains: Gains, V_pc: Array) -> Array:
    """``Q_od = [ω × m v; ω × I_d ω]`` (6,), eq. 11."""
    v, w = V_pc[:3], V_pc[3:]
    return jnp.concatenate([jnp.cross(w, gains.ideal_mass * v), jnp.cross(w, gains.ideal_inertia @ w)])


def impedance_force(gains: Gains, V_pc: Array, delta: Array, cmd: Command) -> Array:
    """``F_imp = I_od V̇_cmd − K_v (V_pc − V_cmd) + K_p δ`` (6,), eq. 14 with the restoring sign."""
    return ideal_inertia_matrix(gains) @ cmd.A_d - gains.kv * (V_pc - cmd.V_d) + gains.kp * delta


def ideal_acceleration(gains: Gains, V_pc: Array, E_ext: Array, F_imp: Array) -> Array:
    """Eq. 11 solved: ``V̇_pc = I_od⁻¹ (E_ext + F_imp − Q_od)`` (6,)."""
    return jnp.linalg.solve(ideal_inertia_matrix(gains), E_ext + F_imp - ideal_bias(gains, V_pc))


def grasp_wrist_poses(grasps: GraspSet, meas: Measurement) -> tuple[Array, Array]:
    """``g_{c_i w_i}`` from measured poses: (k, 3, 3) and (k, 3)."""

    def one(R_oc, p_oc, R_pw, p_pw):
        R_po, p_po = meas.R_world_obj, meas.p_world_obj
        R_pc, p_pc = se3.compose(R_po, p_po, R_oc, p_oc)
        R_cp, p_cp = se3.inverse(R_pc, p_pc)
        return se3.compose(R_cp, p_cp, R_pw, p_pw)

    return jax.vmap(one)(grasps.R_obj_grasp, grasps.p_obj_grasp, meas.R_world_wrist, meas.p_world_wrist)


def object_module(
    model: LawModel, state: ObjectState, meas: Measurement, cmd: Command
) -> tuple[ObjectOutput, ObjectState]:
    """One cycle of the object module: eq. 11–15, or the baseline named by ``model.gains.variant``.

    Args:
      model: gains, nominal object and grasps, gravity and the module's period.
      state: the module's memory.
      meas: measurements.
      cmd: command at this instant.

    Returns:
      The cycle's outputs and the next state.
    """
    variant = model.gains.variant
    if variant == VARIANT_PER_WORLD:
        branches = [
            lambda m, *rest, v=v: object_module(m.replace(gains=m.gains.replace(variant=v)), *rest) for v in VARIANTS
        ]  # fmt: skip
        return jax.lax.switch(model.gains.variant_index, branches, model, state, meas, cmd)
    if variant == VARIANT_SYMMETRIC:
        return _symmetric_module(model, state, meas, cmd)
    if variant == VARIANT_MASTER_SLAVE:
        return _master_slave_module(model, state, meas, cmd)
    if variant == VARIANT_NO_DISTRIBUTION:
        gains, cmd = _without_distribution_and_contact_point(model.gains, cmd)
        model = model.replace(gains=gains)
    return _impedance_module(model, state, meas, cmd)


@pytree_dataclass
class _GraspTerms:
    """The grasp maps at the measured hand poses and the measured grasp wrenches."""

    R_cw: Array
    p_cw: Array
    S: Array
    W: Array
    W_full: Array
    Wh: Array
    Wh_inv: Array
    f_meas: Array
    F_meas_net: Array


def _grasp_terms(grasps: GraspSet, meas: Measurement) -> _GraspTerms:
    """Eq. 4 and 6 at the measured hand poses; ``f_meas = Sᵀ W_h⁻¹ F_w`` and ``W_S f_meas``."""
    k, dtype = grasps.k, meas.V_obj.dtype
    R_cw, p_cw = grasp_wrist_poses(grasps, meas)
    S = jnp.asarray(grasps.S, dtype)
    W = grasp_matrix(grasps)  # W_S, (6, d)
    Wh_inv = hand_map_inv(R_cw, p_cw)
    f_meas = S.T @ Wh_inv @ meas.F_wrist.reshape(6 * k)  # transmitted components (d,)
    return _GraspTerms(
        R_cw=R_cw,
        p_cw=p_cw,
        S=S,
        W=W,
        W_full=W @ S.T,  # W S Sᵀ = W restricted to transmitted directions, (6, 6k)
        Wh=hand_map(R_cw, p_cw),
        Wh_inv=Wh_inv,
        f_meas=f_meas,
        F_meas_net=W @ f_meas,  # = W_SSH F_w, net wrench of the hands at O
    )


@pytree_dataclass
class _CycleTerms:
    """What every variant reads first: frame C at the measured pose and the grasp maps."""

    r: Array  # (3,) C in the object frame
    g_body: Array  # (3,) gravity, object axes
    V_pc: Array  # (6,) body twist of C (eq. 8)
    delta: Array  # (6,) pose error of C (eq. 13)
    F_d_c: Array  # (6,) commanded environment wrench, C's body axes
    Ad_oc: Array  # (6, 6) twists at O from twists at C
    Ad_co_T: Array  # (6, 6) wrenches at O from wrenches at C
    gt: _GraspTerms


def _cycle_terms(model: LawModel, meas: Measurement, cmd: Command) -> _CycleTerms:
    """Frame C (same orientation as the object, at ``r``; eq. 8): its twist, its pose error
    (eq. 13), gravity and ``F_d`` in its body axes; the grasp maps (eq. 4, 6)."""
    r = cmd.r_obj_contact
    R_po, p_po = meas.R_world_obj, meas.p_world_obj
    return _CycleTerms(
        r=r,
        g_body=objects.gravity_body(R_po, model.g_world),
        V_pc=objects.twist_at_contact(r, meas.V_obj),
        delta=se3.pose_error(R_po, p_po + R_po @ r, cmd.R_d, cmd.p_d),
        F_d_c=se3.block_diag_rot(R_po).T @ cmd.F_d,
        Ad_oc=objects.offset_adjoint(r),
        Ad_co_T=se3.adjoint_inv(jnp.eye(3, dtype=r.dtype), r).T,
        gt=_grasp_terms(model.grasps, meas),
    )


def _cycle_output(
    terms: _CycleTerms,
    *,
    f: Array,
    Vdot_wrist_d: Array,
    Vdot_c_d: Array,
    F_imp: Array,
    F_ext_hat: Array,
    F_net_d: Array,
    f_int_meas: Array,
    integral: Array,
) -> tuple[ObjectOutput, ObjectState]:
    """The cycle's outputs, with the wrist wrenches ``F_wd = W_h S f`` (eq. 15) of the grasp
    components ``f``, and the next state (``acc_prev = Vdot_c_d``)."""
    gt = terms.gt
    out = ObjectOutput(
        Vdot_wrist_d=Vdot_wrist_d,
        F_wrist_d=(gt.Wh @ gt.S @ f).reshape(Vdot_wrist_d.shape),
        Vdot_c_d=Vdot_c_d,
        F_imp=F_imp,
        delta=terms.delta,
        F_ext_hat=F_ext_hat,
        F_net_d=F_net_d,
        f_meas=gt.f_meas,
        f_int_meas=f_int_meas,
    )
    return out, ObjectState(int_integral=integral, acc_prev=Vdot_c_d, fext_filtered=F_ext_hat)


def _hand_accelerations(model: LawModel, gt: _GraspTerms, meas: Measurement, Vdot_po_d: Array) -> Array:
    """Eq. 12: the wrist accelerations (k, 6) that move the object with ``V̇_po = Vdot_po_d``."""
    grasps = model.grasps
    k, dtype = grasps.k, meas.V_obj.dtype
    S = gt.S
    V_h = meas.V_wrist.reshape(6 * k)
    Wh_T_Vh = gt.Wh.T @ V_h  # hands' twists at the grasp frames
    A_Id = -model.gains.null_damping * (Wh_T_Vh - _object_twist_at_grasps(grasps, meas.V_obj))
    N_S = jnp.eye(6 * k, dtype=dtype) - S @ S.T
    Whdot_T_Vh = _hand_map_rate_times_twist(grasps, gt.R_cw, gt.p_cw, meas)
    rhs = S @ (S.T @ (gt.W_full.T @ Vdot_po_d)) + N_S @ A_Id - Whdot_T_Vh
    return (gt.Wh_inv.T @ rhs).reshape(k, 6)  # W_h⁻ᵀ [...]


def _internal_pi(
    model: LawModel, N: Array, f_meas: Array, f_int_d: Array, state: ObjectState
) -> tuple[Array, Array, Array]:
    """Internal-force PI (choice 6): returns the commanded internal components, the measured
    internal part and the clamped integral."""
    gains = model.gains
    f_int_d = N @ f_int_d
    f_int_meas = N @ f_meas
    err = f_int_d - f_int_meas
    integral = jnp.clip(state.int_integral + err * model.dt, -gains.int_limit, gains.int_limit)
    return f_int_d + gains.int_kp * err + gains.int_ki * integral, f_int_meas, integral


def _distribute(
    model: LawModel, gt: _GraspTerms, q_weights: Array, F_net_d: Array, f_int_d: Array, state: ObjectState
) -> tuple[Array, Array, Array]:
    """Load distribution and internal force (eq. 15, choices 5 and 6): the grasp components
    ``f = W_S^{Q+} F_net + N f_int_cmd`` with ``Q = diag(q_weights)``; returns ``f``, the
    measured internal part and the PI's clamped integral."""
    N = null_projector(gt.W, q_weights)
    f_int_cmd, f_int_meas, integral = _internal_pi(model, N, gt.f_meas, f_int_d, state)
    return weighted_pinv(gt.W, q_weights) @ F_net_d + N @ f_int_cmd, f_int_meas, integral


def _filtered(model: LawModel, state: ObjectState, F_ext_raw: Array) -> Array:
    """Optional first-order low-pass (fext_filter_tau = 0: the raw estimate, as in the paper)."""
    dt = model.dt
    alpha = dt / (model.gains.fext_filter_tau + dt)
    return state.fext_filtered + alpha * (F_ext_raw - state.fext_filtered)


def _external_force_estimate(
    model: LawModel, state: ObjectState, cmd: Command, terms: _CycleTerms
) -> tuple[Array, Array, Array]:
    """External-force estimate, eq. 9: ``F_ext = I_O a + Q_O − F`` at C, with ``a`` the
    commanded or the last ideal acceleration (``gains.fext_mode``), optionally low-passed.
    Returns ``(F_ext, I_O, Q_O)`` (the object's inertia and bias wrench at C)."""
    I_O = objects.inertia_at_contact(model.obj, terms.r)
    Q_O = objects.bias_at_contact(model.obj, terms.r, terms.V_pc, terms.g_body)
    a_est = cmd.A_d if model.gains.fext_mode == FEXT_COMMANDED else state.acc_prev
    return _filtered(model, state, I_O @ a_est + Q_O - terms.gt.F_meas_net), I_O, Q_O


def _impedance_module(model: LawModel, state: ObjectState, meas: Measurement, cmd: Command):
    """This paper's object module, eq. 11–15."""
    gains, t = model.gains, _cycle_terms(model, meas, cmd)
    F_imp = impedance_force(gains, t.V_pc, t.delta, cmd)  # eq. 14
    F_ext_hat, I_O, Q_O = _external_force_estimate(model, state, cmd, t)

    # Target impedance (11): E_ext = Ad_{g_oc}ᵀ F_ext − F_d (F_d taken to C's body axes).
    E_ext = t.Ad_oc.T @ F_ext_hat - t.F_d_c
    Vdot_pc_d = ideal_acceleration(gains, t.V_pc, E_ext, F_imp)

    # Net wrench the hands must apply so the real object does that (eq. 15 braces).
    F_net_d = Q_O - F_ext_hat + I_O @ Vdot_pc_d
    f, f_int_meas, integral = _distribute(model, t.gt, gains.q_weights, F_net_d, cmd.f_int_d, state)
    return _cycle_output(
        t,
        f=f,
        Vdot_wrist_d=_hand_accelerations(model, t.gt, meas, t.Ad_oc @ Vdot_pc_d),  # eq. 12
        Vdot_c_d=Vdot_pc_d,
        F_imp=F_imp,
        F_ext_hat=F_ext_hat,
        F_net_d=F_net_d,
        f_int_meas=f_int_meas,
        integral=integral,
    )


# ----------------------------------------------------------------------------- baselines


def _without_distribution_and_contact_point(gains: Gains, cmd: Command) -> tuple[Gains, Command]:
    """``"no_distribution"`` (Schneider and Cannon style): the law with ``Q = I`` (a fixed
    equal split, no dynamic load distribution) and without the contact point: the impedance,
    the dynamics and the external-force estimate are all taken at the centre of mass.

    The command of C becomes the command of O (``p_d − R_d r``, twist and acceleration moved
    by ``Ad_{g_oc}``); the commanded environment wrench ``F_d`` is applied as if at O (its
    moment about O, unknown without C, is dropped).
    """
    r = cmd.r_obj_contact
    Ad_oc = objects.offset_adjoint(r)
    cmd_o = cmd.replace(
        p_d=cmd.p_d - cmd.R_d @ r,
        V_d=Ad_oc @ cmd.V_d,
        A_d=Ad_oc @ cmd.A_d,
        r_obj_contact=jnp.zeros_like(r),
    )
    return gains.replace(q_weights=jnp.ones_like(gains.q_weights)), cmd_o


def _gravity_wrench(obj: ObjectParams, g_body: Array) -> Array:
    """``[−m g; 0]`` (6,), body axes at O: the wrench that holds the nominal object's weight."""
    return jnp.concatenate([-obj.mass * g_body, jnp.zeros(3, g_body.dtype)])


def _symmetric_module(model: LawModel, state: ObjectState, meas: Measurement, cmd: Command):
    """``"symmetric"`` (Uchiyama and Dauchez style): the hands follow the commanded object
    motion (eq. 12 with ``V̇_po = Ad_{g_oc} V̇_cmd``, no feedback in the accelerations) and
    push with a PD wrench on the pose error of C plus gravity compensation,

        ``F_net = Ad_{g_oc}⁻ᵀ (K_p δ + K_v (V_cmd − V_pc) − F_d) + [−m g; 0]``,

    split equally (Moore–Penrose, ``Q = I`` whatever ``q_weights``) with the same
    internal-force PI. No object inertia or Coriolis term anywhere; the external-force
    estimate (read by the task) is the static one, ``[−m g; 0] − W_SSH F_w``.
    """
    gains, t = model.gains, _cycle_terms(model, meas, cmd)
    F_pd = gains.kp * t.delta + gains.kv * (cmd.V_d - t.V_pc)  # at C, body axes
    F_grav = _gravity_wrench(model.obj, t.g_body)
    F_ext_hat = _filtered(model, state, F_grav - t.gt.F_meas_net)
    F_net_d = t.Ad_co_T @ (F_pd - t.F_d_c) + F_grav
    ones = jnp.ones_like(gains.q_weights)
    f, f_int_meas, integral = _distribute(model, t.gt, ones, F_net_d, cmd.f_int_d, state)
    return _cycle_output(
        t,
        f=f,
        Vdot_wrist_d=_hand_accelerations(model, t.gt, meas, t.Ad_oc @ cmd.A_d),
        Vdot_c_d=cmd.A_d,
        F_imp=F_pd,
        F_ext_hat=F_ext_hat,
        F_net_d=F_net_d,
        f_int_meas=f_int_meas,
        integral=integral,
    )


MASTER = 0  # the position-controlled arm of "master_slave"


def master_gains(gains: Gains) -> tuple[Array, Array]:
    """The master's wrist PD per unit mass, (6,) each: ``K_p / m_d`` (1/s², the law's
    bandwidth) and critical damping ``2 √(K_p / m_d)`` (1/s)."""
    kp = gains.kp / gains.ideal_mass
    return kp, 2.0 * jnp.sqrt(kp)


def master_wrist_target(grasps: GraspSet, gt_R_cw: Array, gt_p_cw: Array, cmd: Command) -> tuple[Array, Array]:
    """The master's desired wrist pose: ``g_pw = g_po^d g_oc₁ g_c₁w`` with ``g_po^d`` the
    commanded pose of O (``(R_d, p_d − R_d r)``) and ``g_c₁w`` the measured grasp offset."""
    R_po_d, p_po_d = cmd.R_d, cmd.p_d - cmd.R_d @ cmd.r_obj_contact
    R_pc, p_pc = se3.compose(R_po_d, p_po_d, grasps.R_obj_grasp[MASTER], grasps.p_obj_grasp[MASTER])
    return se3.compose(R_pc, p_pc, gt_R_cw[MASTER], gt_p_cw[MASTER])


def _master_slave_module(model: LawModel, state: ObjectState, meas: Measurement, cmd: Command):
    """``"master_slave"``: arm 0 (the master) is position-controlled along its share of the
    commanded object trajectory, the others (slaves) comply with a force loop.

    * Feedforward, every arm: eq. 12 with the commanded object acceleration,
      ``V̇_po = Ad_{g_oc} V̇_cmd``.
    * Master: ``F_wd = 0`` and ``V̇_w = V̇_ff + K_p' δ_w + K_v' (V_w^d − V_w)``, with ``δ_w``
      the pose error (eq. 13 form, wrist body axes) of its wrist against
      :func:`master_wrist_target`, ``V_w^d`` the commanded object twist seen at its wrist
      and the stiff PD of :func:`master_gains`. It carries whatever the slaves do not.
    * Slaves: ``V̇_w = V̇_ff`` and a PI force loop on their transmitted components,
      ``f = f_s + k_P (f_s − f_meas) + k_I ∫ (f_s − f_meas)`` (the law's ``int_kp``,
      ``int_ki``, ``int_limit``), towards their load share ``f_s``: the Moore–Penrose
      (equal) split over all arms of the static load ``[−m g; 0] − Ad_{g_oc}⁻ᵀ F_d``, the
      share that makes the internal force zero when the master carries its own.
    * The external-force estimate (read by the task) is the law's eq. 9
      (:func:`_external_force_estimate`).
    """
    gains, grasps, t = model.gains, model.grasps, _cycle_terms(model, meas, cmd)
    gt, k = t.gt, grasps.k
    F_ext_hat = _external_force_estimate(model, state, cmd, t)[0]

    Vdot_ff = _hand_accelerations(model, gt, meas, t.Ad_oc @ cmd.A_d)
    V_w_d = (gt.Wh_inv.T @ (gt.S @ (gt.S.T @ (gt.W_full.T @ (t.Ad_oc @ cmd.V_d))))).reshape(k, 6)
    R_w_d, p_w_d = master_wrist_target(grasps, gt.R_cw, gt.p_cw, cmd)
    delta_w = se3.pose_error(meas.R_world_wrist[MASTER], meas.p_world_wrist[MASTER], R_w_d, p_w_d)
    kp_m, kv_m = master_gains(gains)
    Vdot_master = Vdot_ff[MASTER] + kp_m * delta_w + kv_m * (V_w_d[MASTER] - meas.V_wrist[MASTER])

    F_load = _gravity_wrench(model.obj, t.g_body) - t.Ad_co_T @ t.F_d_c
    ones = jnp.ones_like(gains.q_weights)
    f_share = weighted_pinv(gt.W, ones) @ F_load
    slave = jnp.asarray(grasps.arm_of_component != MASTER, gt.f_meas.dtype)
    err = slave * (f_share - gt.f_meas)
    integral = jnp.clip(state.int_integral + err * model.dt, -gains.int_limit, gains.int_limit)
    f = slave * (f_share + gains.int_kp * err + gains.int_ki * integral)
    return _cycle_output(
        t,
        f=f,
        Vdot_wrist_d=Vdot_ff.at[MASTER].set(Vdot_master),
        Vdot_c_d=cmd.A_d,
        F_imp=jnp.zeros(6, t.delta.dtype),
        F_ext_hat=F_ext_hat,
        F_net_d=gt.W @ f,
        f_int_meas=null_projector(gt.W, ones) @ gt.f_meas,
        integral=integral,
    )


def _object_twist_at_grasps(grasps: GraspSet, V_obj: Array) -> Array:
    """``Wᵀ V_o`` (6k,): the object's body twist seen at every grasp frame."""
    ads = jax.vmap(se3.adjoint_inv)(grasps.R_obj_grasp, grasps.p_obj_grasp)
    return jnp.einsum("kij,j->ki", ads, V_obj).reshape(-1)


def _hand_map_rate_times_twist(grasps: GraspSet, R_cw: Array, p_cw: Array, meas: Measurement) -> Array:
    """``Ẇ_hᵀ V_h`` (6k,): ``d/dt(Ad_{g_cw}) V_w = Ad_{g_cw} ad_{V_rel} V_w``.

    ``V_rel = V_w − Ad_{g_wc} V_c`` is the body twist of ``g_cw`` (wrist relative to grasp
    frame); it vanishes for a rigid grasp, and so does this term.
    """
    V_c = _object_twist_at_grasps(grasps, meas.V_obj).reshape(-1, 6)

    def one(R, p, V_w, V_ci):
        V_rel = V_w - se3.adjoint_inv(R, p) @ V_ci
        return se3.adjoint(R, p) @ (se3.ad(V_rel) @ V_w)

    return jax.vmap(one)(R_cw, p_cw, meas.V_wrist, V_c).reshape(-1)


@pytree_dataclass
class ArmOutput:
    """One arm module cycle.

    Attributes:
      tau: (n,) joint torques, N·m (clipped to the arm's limits).
      qdd_d: (n,) the joint accelerations asked for.
      sigma_min: () smallest singular value of the wrist Jacobian.
      near_singular: () bool, ``sigma_min < sigma_threshold``.
      saturated: () bool, some torque hit its limit.
      self_motion: (2,) the self-motion's speed (rad/s) and posture error (rad),
        :func:`self_motion`; zero for a 6-joint arm (no self-motion).
    """

    tau: Array
    qdd_d: Array
    sigma_min: Array
    near_singular: Array
    saturated: Array
    self_motion: Array


def dls_damping(sigma_min: Array, gains: Gains) -> Array:
    """The damping ``λ²`` of the damped least-squares inverses: ``λ_max² (1 − (σ/σ_0)²)``
    below ``σ_0 = sigma_threshold`` and 0 above (Nakamura and Hanafusa), so away from
    singularities the inverses are exact."""
    ratio = sigma_min / gains.sigma_threshold
    return jnp.where(ratio < 1.0, gains.dls_lambda**2 * (1.0 - ratio**2), 0.0)


def damped_pinv(J: Array, sigma_min: Array, gains: Gains) -> Array:
    """Damped least-squares inverse ``Jᵀ (J Jᵀ + λ² I)⁻¹`` (n, 6), λ² of :func:`dls_damping`."""
    lam2 = dls_damping(sigma_min, gains)
    return J.T @ jnp.linalg.inv(J @ J.T + lam2 * jnp.eye(J.shape[0], dtype=J.dtype))


def consistent_inverse(J: Array, M: Array, lam2: Array) -> Array:
    """(n, 6) Khatib's dynamically consistent inverse ``J̄ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ + λ² I)⁻¹`` of
    the (6, n) Jacobian ``J`` under the inertia ``M``, damped by ``λ²`` (``lam2``)."""
    Minv_JT = jnp.linalg.solve(M, J.T)  # (n, 6)
    return Minv_JT @ jnp.linalg.inv(J @ Minv_JT + lam2 * jnp.eye(J.shape[0], dtype=J.dtype))


def null_space_torque(
    gains: Gains, arm: arm_model.ArmModel, J: Array, M: Array, q: Array, qd: Array, sigma_min: Array
) -> Array:
    """Eq. 16's redundancy term for an arm of n > 6 joints (scenes/README.md, "7-joint arms").

    ``τ_null = (I − Jᵀ J̄ᵀ) M (−k (q − q_rest) − d q̇)`` with Khatib's dynamically consistent
    inverse ``J̄`` (:func:`consistent_inverse`): ``J M⁻¹ τ_null = 0`` (with λ = 0), so the
    torque moves the arm only in its self-motion, never the wrist, and drives that motion
    toward the model's rest posture ``arm.q_rest`` (``k = posture_kp``, ``d = posture_kv``).
    λ² is :func:`dls_damping`'s, as in :func:`damped_pinv`, so near a singularity the
    task-space inertia stays bounded.
    """
    J_bar = consistent_inverse(J, M, dls_damping(sigma_min, gains))
    z = M @ (-gains.posture_kp * (q - arm.q_rest) - gains.posture_kv * qd)
    return z - J.T @ (J_bar.T @ z)


def self_motion(
    gains: Gains, arm: arm_model.ArmModel, J: Array, M: Array, q: Array, qd: Array, sigma_min: Array
) -> Array:
    """(2,) a redundant arm's self-motion: ``‖(I − J̄ J) q̇‖`` (rad/s), the speed of the joint
    motion that leaves the wrist still, and ``‖(I − J̄ J)(q − q_rest)‖`` (rad), the posture
    error :func:`null_space_torque` drives to zero (``J̄`` and its damping as there). The
    norm's derivative at zero (the plant at rest at its home posture) is taken as 0."""
    J_bar = consistent_inverse(J, M, dls_damping(sigma_min, gains))
    x = jnp.stack([qd, q - arm.q_rest], axis=1)  # (n, 2)
    y = x - J_bar @ (J @ x)
    sq = jnp.sum(y * y, axis=0)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def arm_module(
    gains: Gains,
    arm: arm_model.ArmModel,
    q: Array,
    qd: Array,
    Vdot_wrist_d: Array,
    F_wrist_d: Array,
    friction_eps: float = 1e-2,
) -> ArmOutput:
    """Eq. 16 in joint space for one arm: ``τ = M q̈_d + h + Jᵀ F_wd + τ_friction (+ τ_null)``.

    ``q̈_d = J^{DLS} (V̇_wd − J̇ q̇)`` realises the desired wrist acceleration; ``Jᵀ F_wd``
    makes the hand push on the object with the desired wrench (the object pushes back
    with ``−F_wd``); the nominal joint friction is compensated at the measured ``q̇``
    (eq. 16 has no friction term: the paper's arm model is ideal). An arm of more than 6
    joints adds :func:`null_space_torque` (its model carries ``q_rest``); for 6 joints the
    term is absent from the program (``J`` is square, its null space empty).

    Args:
      gains: the law's gains (DLS settings).
      arm: the controller's nominal model of this arm (wrist = its tool frame).
      q, qd: (n,) joint positions and velocities.
      Vdot_wrist_d: (6,) desired body acceleration of the wrist frame.
      F_wrist_d: (6,) desired wrench of the hand on the object, wrist axes.
      friction_eps: rad/s, smoothing width of the Coulomb friction compensation.
    """
    J, jdot_qdot, M, h = arm.dynamics_terms(q, qd)
    s_min = arm_model.min_singular_value(J)
    qdd_d = damped_pinv(J, s_min, gains) @ (Vdot_wrist_d - jdot_qdot)
    tau = M @ qdd_d + h + J.T @ F_wrist_d + arm_model.friction(arm, qd, friction_eps)
    moving = jnp.zeros(2, tau.dtype)
    if J.shape[1] > J.shape[0]:  # static: a redundant arm
        tau = tau + null_space_torque(gains, arm, J, M, q, qd, s_min)
        moving = self_motion(gains, arm, J, M, q, qd, s_min)
    tau_c = jnp.clip(tau, -arm.tau_max, arm.tau_max)
    return ArmOutput(
        tau=tau_c,
        qdd_d=qdd_d,
        sigma_min=s_min,
        near_singular=s_min < gains.sigma_threshold,
        saturated=jnp.any(jnp.abs(tau) > arm.tau_max),
        self_motion=moving,
    )
