"""Pure-JAX first-order optimisers over pytrees, in the ``init``/``update`` form of optax.

An optimiser is a :class:`GradientTransformation`: a pair of pure functions

* ``init(params) -> state`` and
* ``update(grads, state, params=None) -> (updates, new_state)``,

where ``state`` is a ``NamedTuple`` of arrays (step counters are ``int32`` arrays) and
``updates`` has the structure, shapes and dtypes of ``grads``. Updates are **added** to
the parameters (:func:`apply_updates`), so descent scales by a *negative* step:
``chain(clip_by_global_norm(1.0), scale(-1e-2))``. Transformations compose with
:func:`chain`, first to last. :func:`sgd` and :func:`adam` are such chains.

Everything here is jit-able and scan-able: no Python branching on traced values, no
arrays created at import, and float32 parameters stay float32 (hyperparameters are cast to
each leaf's dtype, so the code also runs under ``jax.numpy_dtype_promotion("strict")``).
Hyperparameters are checked when a transformation is built (a user mistake raises
``ObjimpError`` there); nothing inside ``update`` raises.

Positive gains are optimised in log space. The controller's gains (stiffnesses,
dampings, PI gains, masses) must stay positive. The tuner therefore optimises
``log_gains = to_log(gains)`` and evaluates the objective at ``from_log(log_gains)``; since
every update is added in log space, ``exp`` of the result is positive **whatever the
update**, and the step is relative (a step of ``δ`` scales a gain by ``e^δ``), which suits
gains spanning decades. The only limit is floating point: ``exp`` underflows to 0 below a
log-gain of about -745 (float64) or -103 (float32), and overflows above about 709 / 88;
Adam moves each log-gain by at most about ``lr·(1-b1)/√(1-b2)`` per step (``3.2·lr`` with
the defaults), far from those limits. :func:`project_positive` is the alternative for
optimising in linear space: clip every entry to a positive floor after each update.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax.errors import ObjimpError

__all__ = [
    "AdamState",
    "EmptyState",
    "GradientTransformation",
    "ScaleByScheduleState",
    "Schedule",
    "adam",
    "apply_updates",
    "chain",
    "clip_by_global_norm",
    "constant_schedule",
    "cosine_decay",
    "exponential_decay",
    "from_log",
    "global_norm",
    "linear_schedule",
    "project_positive",
    "scale",
    "scale_by_adam",
    "scale_by_learning_rate",
    "scale_by_schedule",
    "sgd",
    "to_log",
    "warmup_cosine",
]

PyTree = Any
Schedule = Callable[[Array], Array]
"""A step-size schedule: ``count`` (int32 scalar, the number of updates done so far) -> scalar."""

_INT32_MAX = int(np.iinfo(np.int32).max)  # a Python int: no array is created at import


class GradientTransformation(NamedTuple):
    """A pure optimiser: ``init(params) -> state``, ``update(grads, state, params=None) -> (updates, state)``.

    Attributes:
        init: builds the state from the parameters (a pytree of arrays).
        update: maps gradients (same structure as the parameters) and the state to updates of
            the same structure, shapes and dtypes, and the next state. ``params`` is accepted for
            transformations that need it; none here does.
    """

    init: Callable[[PyTree], NamedTuple | tuple]
    update: Callable[..., tuple[PyTree, NamedTuple | tuple]]


class EmptyState(NamedTuple):
    """State of a stateless transformation."""


class ScaleByScheduleState(NamedTuple):
    """State of :func:`scale_by_schedule`.

    Attributes:
        count: () int32, number of updates done so far (saturates at the int32 maximum).
    """

    count: Array


class AdamState(NamedTuple):
    """State of :func:`scale_by_adam`.

    Attributes:
        count: () int32, number of updates done so far (saturates at the int32 maximum).
        mu: first-moment estimate, same structure, shapes and dtypes as the parameters.
        nu: second-moment estimate, same structure, shapes and dtypes as the parameters.
    """

    count: Array
    mu: PyTree
    nu: PyTree


# --------------------------------------------------------------------------------------------
# helpers


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ObjimpError(message)


def _is_number(x: Any) -> bool:
    """True for a concrete real scalar (Python or NumPy number, or a 0-d concrete array)."""
    if isinstance(x, jax.core.Tracer):
        return False
    try:
        a = np.asarray(x)
    except Exception:
        return False
    return a.shape == () and np.issubdtype(a.dtype, np.number) and not np.issubdtype(a.dtype, np.complexfloating)


def _check_steps(value: Any, name: str, minimum: int) -> None:
    """A step count given as an integer >= ``minimum`` (Python or NumPy int, or an integral float)."""
    ok = _is_number(value) and float(value).is_integer() and int(value) >= minimum
    _check(ok, f"{name} must be an integer >= {minimum}, got {value!r}")


def _zero_count() -> Array:
    return jnp.zeros((), jnp.int32)


def _safe_increment(count: Array) -> Array:
    """``count + 1`` for an int32 counter, saturating instead of wrapping to negative."""
    return jnp.where(count < _INT32_MAX, count + 1, _INT32_MAX).astype(jnp.int32)


def _cast_like(value: Any, leaf: Array) -> Array:
    """A scalar hyperparameter in the leaf's dtype (keeps float32 leaves float32)."""
    return jnp.asarray(value).astype(jnp.result_type(leaf))


def _float_count(count: Array | int) -> Array:
    """The step counter as a float scalar of the default float dtype."""
    return jnp.asarray(count).astype(jnp.result_type(float))


# --------------------------------------------------------------------------------------------
# applying updates and composing


def apply_updates(params: PyTree, updates: PyTree) -> PyTree:
    """``params + updates`` leaf by leaf, each result in the parameter's dtype.

    Args:
        params: pytree of arrays, any shapes.
        updates: pytree of the same structure and shapes (e.g. from ``update``).

    Returns:
        The new parameters, same structure, shapes and dtypes as ``params``.
    """
    return jax.tree.map(lambda p, u: jnp.asarray(p + jnp.asarray(u).astype(jnp.result_type(p))), params, updates)


def chain(*transforms: GradientTransformation) -> GradientTransformation:
    """Compose transformations: the updates of each are the gradients of the next.

    Args:
        *transforms: applied first to last (``chain(clip_by_global_norm(1.0), scale(-lr))``
            clips the gradient, then scales it).

    Returns:
        A transformation whose state is the tuple of the inner states, in order.
    """
    for t in transforms:
        _check(isinstance(t, GradientTransformation), f"chain takes GradientTransformations, got {type(t).__name__}")

    def init(params: PyTree) -> tuple:
        return tuple(t.init(params) for t in transforms)

    def update(grads: PyTree, state: tuple, params: PyTree = None) -> tuple[PyTree, tuple]:
        new_states = []
        for t, s in zip(transforms, state, strict=True):
            grads, s = t.update(grads, s, params)
            new_states.append(s)
        return grads, tuple(new_states)

    return GradientTransformation(init, update)


# --------------------------------------------------------------------------------------------
# building blocks


def scale(step: float | Array) -> GradientTransformation:
    """Multiply every update by a fixed scalar ``step`` (negative for descent).

    Args:
        step: () scalar; cast to each leaf's dtype.
    """
    _check(_is_number(step) or isinstance(step, jax.core.Tracer), f"scale step must be a scalar, got {step!r}")

    def init(params: PyTree) -> EmptyState:
        del params
        return EmptyState()

    def update(grads: PyTree, state: EmptyState, params: PyTree = None) -> tuple[PyTree, EmptyState]:
        del params
        return jax.tree.map(lambda g: g * _cast_like(step, g), grads), state

    return GradientTransformation(init, update)


def scale_by_schedule(schedule: Schedule) -> GradientTransformation:
    """Multiply the updates by ``schedule(count)``, ``count`` the number of updates done so far.

    The first update uses ``schedule(0)``. As with :func:`scale`, the sign is the caller's: a
    descent schedule returns negative values (see :func:`scale_by_learning_rate`).

    Args:
        schedule: ``count`` (() int32) -> () step size.
    """
    _check(callable(schedule), f"scale_by_schedule takes a callable schedule, got {schedule!r}")

    def init(params: PyTree) -> ScaleByScheduleState:
        del params
        return ScaleByScheduleState(count=_zero_count())

    def update(
        grads: PyTree, state: ScaleByScheduleState, params: PyTree = None
    ) -> tuple[PyTree, ScaleByScheduleState]:
        del params
        step = schedule(state.count)
        updates = jax.tree.map(lambda g: g * _cast_like(step, g), grads)
        return updates, ScaleByScheduleState(count=_safe_increment(state.count))

    return GradientTransformation(init, update)


def scale_by_learning_rate(learning_rate: float | Schedule) -> GradientTransformation:
    """Descent step: multiply by ``-learning_rate`` (a number or a schedule of the count).

    Args:
        learning_rate: positive step size, or a schedule ``count -> step size``.
    """
    if callable(learning_rate):
        return scale_by_schedule(lambda count: -learning_rate(count))
    if isinstance(learning_rate, jax.core.Tracer):  # e.g. a learning rate being tuned itself
        return scale(-learning_rate)
    _check(_is_number(learning_rate), f"learning_rate must be a number or a schedule, got {learning_rate!r}")
    _check(float(learning_rate) >= 0.0, f"learning_rate must be >= 0, got {learning_rate}")
    return scale(-learning_rate)


def scale_by_adam(
    b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8, *, eps_root: float = 0.0
) -> GradientTransformation:
    """Adam's bias-corrected direction ``m̂ / (√(v̂ + eps_root) + eps)`` (Kingma and Ba, 2015, Alg. 1).

    With ``t`` the number of updates including this one, ``m ← b1 m + (1-b1) g``,
    ``v ← b2 v + (1-b2) g²``, ``m̂ = m / (1 - b1ᵗ)``, ``v̂ = v / (1 - b2ᵗ)``. The learning rate is
    applied by a later transformation (see :func:`adam`).

    Args:
        b1: decay of the first moment, in [0, 1).
        b2: decay of the second moment, in [0, 1).
        eps: added to ``√v̂`` (outside the root, as in the paper), >= 0.
        eps_root: added to ``v̂`` inside the root, >= 0. Leave 0 unless you differentiate
            *through* the optimiser: ``√`` has an infinite derivative at ``v̂ = 0``.

    Returns:
        A transformation with :class:`AdamState` (moments in the parameters' dtypes).
    """
    for name, value in (("b1", b1), ("b2", b2)):
        _check(_is_number(value) and 0.0 <= float(value) < 1.0, f"Adam {name} must be in [0, 1), got {value!r}")
    for name, value in (("eps", eps), ("eps_root", eps_root)):
        _check(_is_number(value) and float(value) >= 0.0, f"Adam {name} must be >= 0, got {value!r}")

    def init(params: PyTree) -> AdamState:
        zeros = jax.tree.map(jnp.zeros_like, params)
        return AdamState(count=_zero_count(), mu=zeros, nu=jax.tree.map(jnp.zeros_like, params))

    def update(grads: PyTree, state: AdamState, params: PyTree = None) -> tuple[PyTree, AdamState]:
        del params
        mu = jax.tree.map(lambda m, g: b1 * m + (1.0 - b1) * g, state.mu, grads)
        nu = jax.tree.map(lambda v, g: b2 * v + (1.0 - b2) * (g * g), state.nu, grads)
        count = _safe_increment(state.count)

        def direction(m: Array, v: Array) -> Array:
            t = count.astype(jnp.result_type(m))
            m_hat = m / (1.0 - _cast_like(b1, m) ** t)
            v_hat = v / (1.0 - _cast_like(b2, v) ** t)
            return m_hat / (jnp.sqrt(v_hat + eps_root) + eps)

        updates = jax.tree.map(direction, mu, nu)
        return updates, AdamState(count=count, mu=mu, nu=nu)

    return GradientTransformation(init, update)


def global_norm(tree: PyTree) -> Array:
    """``√(Σ x²)`` over every entry of every leaf; value *and* gradient finite at zero.

    Args:
        tree: pytree of arrays.

    Returns:
        () scalar in the widest dtype of the leaves.
    """
    leaves = jax.tree.leaves(tree)
    if not leaves:
        return jnp.zeros(())
    sq = sum(jnp.sum(jnp.square(x)) for x in leaves)
    positive = sq > 0
    # double where: the untaken branch must be finite too, or its gradient poisons the taken one
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, jnp.ones_like(sq))), jnp.zeros_like(sq))


def clip_by_global_norm(max_norm: float) -> GradientTransformation:
    """Scale all updates together so that their global norm is at most ``max_norm``.

    Updates with ``global_norm <= max_norm`` pass unchanged; larger ones are multiplied by
    ``max_norm / global_norm`` (direction kept). Value and gradient are finite at zero.

    Args:
        max_norm: positive bound on the global 2-norm over all leaves.
    """
    _check(_is_number(max_norm) and float(max_norm) > 0.0, f"max_norm must be > 0, got {max_norm!r}")

    def init(params: PyTree) -> EmptyState:
        del params
        return EmptyState()

    def update(grads: PyTree, state: EmptyState, params: PyTree = None) -> tuple[PyTree, EmptyState]:
        del params
        norm = global_norm(grads)
        clip = norm > max_norm
        # the denominator is only used where clip holds (norm > max_norm > 0); elsewhere 1
        factor = jnp.where(clip, max_norm / jnp.where(clip, norm, jnp.ones_like(norm)), jnp.ones_like(norm))
        return jax.tree.map(lambda g: g * factor.astype(jnp.result_type(g)), grads), state

    return GradientTransformation(init, update)


# --------------------------------------------------------------------------------------------
# schedules: count (number of updates done so far) -> step size


def constant_schedule(value: float) -> Schedule:
    """``count -> value``.

    Args:
        value: the step size.
    """
    _check(_is_number(value), f"constant_schedule takes a number, got {value!r}")

    def schedule(count: Array | int) -> Array:
        return jnp.full((), value, jnp.result_type(_float_count(count)))

    return schedule


def linear_schedule(init_value: float, end_value: float, transition_steps: int) -> Schedule:
    """Linear from ``init_value`` at count 0 to ``end_value`` at ``transition_steps``, then constant.

    Args:
        init_value: value at count 0.
        end_value: value from ``transition_steps`` on.
        transition_steps: positive number of steps of the ramp.
    """
    _check(_is_number(init_value) and _is_number(end_value), "linear_schedule values must be numbers")
    _check_steps(transition_steps, "transition_steps", 1)

    def schedule(count: Array | int) -> Array:
        frac = jnp.clip(_float_count(count) / transition_steps, 0.0, 1.0)
        return init_value + (end_value - init_value) * frac

    return schedule


def exponential_decay(
    init_value: float,
    decay_rate: float,
    transition_steps: int,
    *,
    staircase: bool = False,
    end_value: float | None = None,
) -> Schedule:
    """``init_value · decay_rate^(count / transition_steps)``.

    Args:
        init_value: value at count 0.
        decay_rate: positive factor applied every ``transition_steps`` (below 1 decays).
        transition_steps: positive number of steps per factor ``decay_rate``.
        staircase: use ``floor(count / transition_steps)`` (piecewise constant).
        end_value: optional bound: a floor when ``decay_rate < 1``, a ceiling when ``> 1``.
    """
    _check(_is_number(init_value), f"init_value must be a number, got {init_value!r}")
    _check(_is_number(decay_rate) and decay_rate > 0, f"decay_rate must be > 0, got {decay_rate!r}")
    _check_steps(transition_steps, "transition_steps", 1)
    _check(end_value is None or _is_number(end_value), f"end_value must be a number or None, got {end_value!r}")

    def schedule(count: Array | int) -> Array:
        p = _float_count(count) / transition_steps
        if staircase:  # static choice, resolved when the schedule is built
            p = jnp.floor(p)
        value = init_value * jnp.power(jnp.asarray(decay_rate, p.dtype), p)
        if end_value is not None:
            value = jnp.maximum(value, end_value) if decay_rate < 1 else jnp.minimum(value, end_value)
        return value

    return schedule


def cosine_decay(init_value: float, decay_steps: int, alpha: float = 0.0) -> Schedule:
    """Half a cosine from ``init_value`` at count 0 to ``alpha · init_value`` at ``decay_steps``, then constant.

    ``init_value · ((1 - alpha) · ½ (1 + cos(π · min(count, decay_steps) / decay_steps)) + alpha)``.

    Args:
        init_value: value at count 0.
        decay_steps: positive length of the decay.
        alpha: final value as a fraction of ``init_value``.
    """
    _check(_is_number(init_value) and _is_number(alpha), "cosine_decay init_value and alpha must be numbers")
    _check_steps(decay_steps, "decay_steps", 1)

    def schedule(count: Array | int) -> Array:
        frac = jnp.minimum(_float_count(count), decay_steps) / decay_steps
        cosine = 0.5 * (1.0 + jnp.cos(jnp.pi * frac))
        return init_value * ((1.0 - alpha) * cosine + alpha)

    return schedule


def warmup_cosine(
    init_value: float, peak_value: float, warmup_steps: int, decay_steps: int, end_value: float = 0.0
) -> Schedule:
    """Linear warm-up from ``init_value`` to ``peak_value``, then a cosine down to ``end_value``.

    As optax's ``warmup_cosine_decay_schedule``: ``decay_steps`` is the *total* length,
    warm-up included; the value is ``peak_value`` at ``warmup_steps`` and ``end_value`` from
    ``decay_steps`` on.

    Args:
        init_value: value at count 0.
        peak_value: value at ``warmup_steps``.
        warmup_steps: int >= 0, length of the ramp.
        decay_steps: int > ``warmup_steps``, total length of warm-up and decay.
        end_value: value from ``decay_steps`` on.
    """
    _check(all(_is_number(v) for v in (init_value, peak_value, end_value)), "warmup_cosine values must be numbers")
    _check_steps(warmup_steps, "warmup_steps", 0)
    _check_steps(decay_steps, "decay_steps (warm-up included)", int(warmup_steps) + 1)
    if peak_value == 0:  # the cosine is written relative to the peak
        decay = constant_schedule(end_value)
    else:
        decay = cosine_decay(peak_value, int(decay_steps) - int(warmup_steps), end_value / peak_value)
    if warmup_steps == 0:  # static: no ramp to divide by
        return lambda count: decay(_float_count(count))
    ramp = linear_schedule(init_value, peak_value, warmup_steps)

    def schedule(count: Array | int) -> Array:
        c = _float_count(count)
        return jnp.where(c < warmup_steps, ramp(c), decay(c - warmup_steps))

    return schedule


# --------------------------------------------------------------------------------------------
# optimisers


def sgd(learning_rate: float | Schedule) -> GradientTransformation:
    """Plain gradient descent: ``updates = -learning_rate · grads``.

    Args:
        learning_rate: positive step size or a schedule ``count -> step size``.

    Returns:
        ``chain(scale_by_learning_rate(learning_rate))``.
    """
    return chain(scale_by_learning_rate(learning_rate))


def adam(
    learning_rate: float | Schedule, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8
) -> GradientTransformation:
    """Adam (Kingma and Ba, 2015): ``updates = -learning_rate · m̂ / (√v̂ + eps)``.

    Args:
        learning_rate: positive step size or a schedule ``count -> step size``.
        b1: decay of the first moment, in [0, 1).
        b2: decay of the second moment, in [0, 1).
        eps: added to ``√v̂``.

    Returns:
        ``chain(scale_by_adam(b1, b2, eps), scale_by_learning_rate(learning_rate))``; its state
        is ``(AdamState, EmptyState | ScaleByScheduleState)``.
    """
    return chain(scale_by_adam(b1, b2, eps), scale_by_learning_rate(learning_rate))


# --------------------------------------------------------------------------------------------
# positivity of gains


def _check_positive_concrete(params: PyTree, what: str) -> None:
    """Raise ``ObjimpError`` naming the first non-positive concrete leaf; traced leaves pass."""
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        if isinstance(leaf, jax.core.Tracer):
            continue
        a = np.asarray(leaf)
        if not np.all(a > 0):
            name = jax.tree_util.keystr(path) or "<root>"
            raise ObjimpError(f"{what}: gain {name} must be > 0 (and not NaN), got min {np.nanmin(a) if a.size else a}")


def to_log(params: PyTree) -> PyTree:
    """Elementwise ``log`` over a pytree of positive gains (the tuner's coordinates).

    Called on concrete values (the boundary), a non-positive or NaN entry raises
    ``ObjimpError`` naming the leaf; on traced values it is a plain ``log``.

    Args:
        params: pytree of positive arrays, any shapes.

    Returns:
        Same structure, shapes and dtypes.
    """
    _check_positive_concrete(params, "to_log")
    return jax.tree.map(jnp.log, params)


def from_log(log_params: PyTree) -> PyTree:
    """Elementwise ``exp`` over a pytree: the gains for log-space coordinates, always > 0.

    Args:
        log_params: pytree of arrays, any shapes (finite entries in about (-745, 709) in
            float64, (-103, 88) in float32, so that ``exp`` neither underflows nor overflows).

    Returns:
        Same structure, shapes and dtypes, every entry positive.
    """
    return jax.tree.map(jnp.exp, log_params)


def project_positive(params: PyTree, floor: float | PyTree) -> PyTree:
    """Clip every entry to at least ``floor``: the linear-space alternative to log space.

    Apply after :func:`apply_updates`. The projection is not differentiable at the floor
    (and has zero gradient below it), so use it on the optimiser's iterates, not inside an
    objective.

    Args:
        params: pytree of arrays, any shapes.
        floor: positive scalar for every entry, or a pytree of the same structure as
            ``params`` with positive leaves broadcastable to theirs.

    Returns:
        Same structure, shapes and dtypes; NaN entries stay NaN.
    """
    if jax.tree.structure(floor) == jax.tree.structure(params) and not _is_number(floor):
        _check_positive_concrete(floor, "project_positive floor")
        return jax.tree.map(lambda p, f: jnp.maximum(p, _cast_like(f, p)), params, floor)
    _check(
        isinstance(floor, jax.core.Tracer) or (_is_number(floor) and float(floor) > 0),
        f"project_positive floor must be a positive scalar or a pytree like params, got {floor!r}",
    )
    return jax.tree.map(lambda p: jnp.maximum(p, _cast_like(floor, p)), params)
