"""User-facing errors: one line, naming the problem.

Everything a user can get wrong (a gain, a grasp set, a config, a scene name) raises
``ObjimpError``; the CLI prints its message on one line and exits non-zero.
"""


class ObjimpError(ValueError):
    """A user mistake, reported in one line."""
