"""The baselines the paper argues against, run in the same closed loop as its law.

``python -m experiments.baselines.run --out DIR`` (see :mod:`experiments.baselines.run`).
"""
