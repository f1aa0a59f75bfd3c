"""Gain tuning for objimp-jax: pure-JAX optimisers, objectives from the paper's bounds, search.

``optim`` holds the optimisers (``init``/``update`` pairs over pytrees, composed with
``chain``) and the log-space helpers for positive gains; its public names are re-exported
here.
"""

from tuning.optim import (
    AdamState,
    EmptyState,
    GradientTransformation,
    ScaleByScheduleState,
    Schedule,
    adam,
    apply_updates,
    chain,
    clip_by_global_norm,
    constant_schedule,
    cosine_decay,
    exponential_decay,
    from_log,
    global_norm,
    linear_schedule,
    project_positive,
    scale,
    scale_by_adam,
    scale_by_learning_rate,
    scale_by_schedule,
    sgd,
    to_log,
    warmup_cosine,
)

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
