"""Frozen dataclasses registered as JAX pytrees, and a declarative form of a pytree's structure.

Array fields are pytree leaves (traced); fields marked with ``static_field()`` are part of
the tree structure (hashable Python values resolved once, never traced).

:func:`describe` writes a structure (a ``PyTreeDef`` of tuples, lists, dicts, ``None`` and
this module's dataclasses) as JSON-able data, :func:`rebuild` makes the structure again;
a class is found by name among this module's registered dataclasses only, so reading a
description runs no code of its own (the program cache: :mod:`objimp_jax.programs`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")

# The classes made by pytree_dataclass, by "module.QualName": the only classes rebuild() takes.
REGISTERED: dict[str, type] = {}


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static metadata of the pytree, not a leaf."""
    metadata = dict(kwargs.pop("metadata", {}))
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass and register it with ``jax.tree_util``.

    The class gains a ``replace(**changes)`` method.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)

    cls.replace = replace  # type: ignore[attr-defined]
    REGISTERED[_name(cls)] = cls
    return cls


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


_CONTAINERS = {tuple: "tuple", list: "list", type(None): "None"}
_CONTAINER_OF = {v: k for k, v in _CONTAINERS.items()}
_SCALARS = (str, int, float, bool, type(None))


def _meta(v: Any) -> Any:
    """A static field's value as JSON (tuples tagged, so that they come back as tuples)."""
    if isinstance(v, _SCALARS):
        return v
    if isinstance(v, tuple):
        return {"tuple": [_meta(x) for x in v]}
    raise TypeError(f"a static field of type {type(v).__name__} has no declarative form")


def _unmeta(v: Any) -> Any:
    if isinstance(v, dict):
        if set(v) != {"tuple"} or not isinstance(v["tuple"], list):
            raise ValueError(f"not a static value: {v!r}")
        return tuple(_unmeta(x) for x in v["tuple"])
    if not isinstance(v, _SCALARS):
        raise ValueError(f"not a static value: {v!r}")
    return v


def describe(treedef: Any) -> Any:
    """``treedef`` as JSON-able data: ``"*"`` for a leaf, else ``{"node": kind, ...}`` with
    its children. Raises TypeError for a node of another kind."""
    nd = treedef.node_data()
    if nd is None:
        return "*"
    kind, aux = nd
    out: dict[str, Any] = {"children": [describe(c) for c in treedef.children()]}
    if kind in _CONTAINERS:
        out["node"] = _CONTAINERS[kind]
    elif kind is dict:
        if not all(isinstance(k, str) for k in aux):
            raise TypeError("a dict with keys other than strings has no declarative form")
        out.update(node="dict", keys=list(aux))
    elif REGISTERED.get(_name(kind)) is kind:
        out.update(node="dataclass", name=_name(kind), meta=[_meta(v) for v in aux])
    else:
        raise TypeError(f"a pytree node of type {_name(kind)} has no declarative form")
    return out


def rebuild(spec: Any) -> Any:
    """The ``PyTreeDef`` that :func:`describe` wrote as ``spec``. Raises ValueError for a
    description that is malformed or names a class not registered here."""
    if spec == "*":
        return jax.tree_util.tree_structure(0)
    if not isinstance(spec, dict) or not isinstance(spec.get("children"), list):
        raise ValueError(f"not a pytree description: {str(spec)[:80]}")
    node = spec.get("node")
    if node in _CONTAINER_OF:
        nd = (_CONTAINER_OF[node], None)
    elif node == "dict":
        keys = spec.get("keys")
        if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
            raise ValueError("a dict's keys are not a list of strings")
        nd = (dict, keys)
    elif node == "dataclass":
        cls = REGISTERED.get(spec.get("name"))
        if cls is None:
            raise ValueError(f"no registered pytree class {spec.get('name')!r}")
        nd = (cls, tuple(_unmeta(v) for v in spec.get("meta", [])))
    else:
        raise ValueError(f"unknown pytree node {node!r}")
    children = [rebuild(c) for c in spec["children"]]
    return jax.tree_util.PyTreeDef.from_node_data_and_children(jax.tree_util.default_registry, nd, children)
