"""A job's tables and records: per-world metrics as flat columns, the results table as
CSV and Parquet, the versions a job ran with, and values made JSON-able.
"""

from __future__ import annotations

import csv
import io
import pathlib
from typing import Any

import jax
import numpy as np

from objimp_jax.grasp import GraspSet
from objimp_jax.outputs import write_bytes, write_text
from objimp_jax.params import gain_columns

AXES = "xyz"


def flat_columns(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-world metrics as 1-D columns: a (n, 3) metric becomes ``name_x``, ``_y``, ``_z``."""
    cols = {}
    for k, v in res.items():
        v = np.asarray(v)
        if v.ndim == 1:
            cols[k] = v
        else:
            flat = v.reshape(len(v), -1)
            names = AXES if flat.shape[1] == 3 else [str(i) for i in range(flat.shape[1])]
            for j, s in enumerate(names):
                cols[f"{k}_{s}"] = flat[:, j]
    return cols


def ordered(cols: dict[str, np.ndarray]) -> list[str]:
    """Metrics first, then ``pass_*``, then ``pass`` and the run's flags."""
    flags = ("pass", "diverged", "near_singular", "torque_saturated")
    m = [k for k in cols if not k.startswith("pass_") and k not in flags]
    return m + [k for k in cols if k.startswith("pass_")] + [k for k in flags if k in cols]


def _cell(v: Any) -> Any:
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return repr(float(v))
    return v


def table(params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None) -> dict[str, Any]:
    """The columns of a results table: each row's parameters, then its metrics
    (:func:`ordered`). A vector gain (a tuple) becomes one numeric column per component,
    ``kp_x`` ... ``kp_rz`` or ``kp_trans``, ``kp_rot`` as it was given
    (:func:`objimp_jax.params.gain_columns`; ``grasps`` names per-component values); the
    value as configured stays in the run's JSON record."""
    out: dict[str, Any] = {}
    for n in list(params[0]) if params else []:
        vals = [p[n] for p in params]
        if any(isinstance(v, tuple) for v in vals):
            for suffix, col in gain_columns(n, vals, grasps).items():
                out[f"{n}_{suffix}" if suffix else n] = col
        else:
            out[n] = vals
    for k in ordered(cols):
        out[k] = np.asarray(cols[k])
    return out


def write_csv(
    path: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> None:
    """:func:`table` as CSV (numbers at full precision), written atomically."""
    t = table(params, cols, grasps)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(list(t))
    for i in range(len(params)):
        w.writerow([_cell(c[i]) for c in t.values()])
    write_text(path, buf.getvalue())


def write_parquet(
    path: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> bool:
    """:func:`table` as Parquet (typed columns, the same names and order as the CSV),
    written atomically; ``False`` (nothing written) where pyarrow is absent."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    buf = pa.BufferOutputStream()
    pq.write_table(pa.table(table(params, cols, grasps)), buf)
    write_bytes(path, buf.getvalue().to_pybytes())
    return True


def write_results(
    out: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> list[str]:
    """``results.csv``, and ``results.parquet`` where pyarrow is installed; the names written."""
    write_csv(out / "results.csv", params, cols, grasps)
    parquet = write_parquet(out / "results.parquet", params, cols, grasps)
    return ["results.csv", *(["results.parquet"] if parquet else [])]


def versions() -> dict[str, str]:
    """The versions a job ran with (:func:`objimp_jax.backends.versions`), its devices and
    the host's CPU model."""
    from objimp_jax import backends

    return {
        **backends.versions(),
        "device": str(jax.devices()[0]),
        "n_devices": str(len(jax.local_devices())),
        "host_cpu": backends.cpu_model(),
    }


def jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        x = float(x)
        return x if np.isfinite(x) else None
    return x
