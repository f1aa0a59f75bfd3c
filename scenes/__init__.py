"""MJCF scenes shipped with objimp-jax, and where to find them.

The files live beside this module (package data ``scenes/*.xml``). ``scenes/README.md``
says what each scene holds and how the dual-arm placement was chosen.
"""

from __future__ import annotations

import pathlib

from objimp_jax.errors import ObjimpError

__all__ = ["known_scenes", "scene_path"]

_SCENE_DIR = pathlib.Path(__file__).resolve().parent


def known_scenes() -> tuple[str, ...]:
    """Names of the shipped scenes (stems of ``scenes/*.xml``), sorted.

    Files whose name starts with ``_`` are fragments included by other scenes, not scenes.
    """
    return tuple(sorted(p.stem for p in _SCENE_DIR.glob("*.xml") if not p.stem.startswith("_")))


def scene_path(name: str) -> pathlib.Path:
    """Path of the shipped scene ``scenes/<name>.xml``.

    Args:
      name: scene name without the ``.xml`` suffix, e.g. ``"puma560"``.

    Returns:
      Absolute path of the MJCF file.

    Raises:
      ObjimpError: if no shipped scene has that name.
    """
    known = known_scenes()
    if name not in known:
        raise ObjimpError(f"unknown scene {name!r}; known scenes: {', '.join(known)}")
    return _SCENE_DIR / f"{name}.xml"
