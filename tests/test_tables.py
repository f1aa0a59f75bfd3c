"""The per-configuration / per-world tables of sweep and Monte Carlo: CSV always, Parquet
with the same rows and typed columns where pyarrow is installed (it is in the test extra);
a vector gain as one numeric column per component."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from objimp_jax.experiments import tables


def _table():
    params = [{"kp": (1000.0, 1600.0), "object_mass_scale": 0.8}, {"kp": (1500.0, 1600.0), "object_mass_scale": 1.2}]
    cols = tables.flat_columns(
        {
            "pos_err_max_m": np.array([[1e-4, 2e-4, 3e-4], [4e-4, 5e-4, 6e-4]]),
            "pass_pos_err": np.array([True, False]),
            "pass": np.array([True, False]),
            "diverged": np.array([False, False]),
        }
    )
    return params, cols


def test_csv_and_parquet_hold_the_same_rows(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    params, cols = _table()
    assert tables.write_results(tmp_path, params, cols) == ["results.csv", "results.parquet"]
    with (tmp_path / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    t = pq.read_table(tmp_path / "results.parquet").to_pydict()
    assert list(t) == list(rows[0])  # same columns, same order
    assert t["kp_trans"] == [1000.0, 1500.0] and t["kp_rot"] == [1600.0, 1600.0] and "kp" not in t
    assert t["object_mass_scale"] == [0.8, 1.2]
    assert t["pos_err_max_m_y"] == [2e-4, 5e-4] and t["pass"] == [True, False]
    for i, r in enumerate(rows):
        assert float(r["pos_err_max_m_z"]) == t["pos_err_max_m_z"][i]
        assert r["pass_pos_err"] == str(t["pass_pos_err"][i])
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_without_pyarrow_only_csv_is_written(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pyarrow(name, *a, **k):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    params, cols = _table()
    assert tables.write_results(tmp_path, params, cols) == ["results.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]


def _csv_rows(path):
    with path.open(newline="") as f:
        return list(csv.reader(f))


def test_a_vector_gain_is_one_numeric_column_per_component(tmp_path):
    """regression: a swept vector gain landed in one text column (``"500.0 1600.0"``)."""
    pq = pytest.importorskip("pyarrow.parquet")
    from objimp_jax.plant import load_scene

    grasps = load_scene("dual_bar").nominal.grasps  # two rigid grasps: d = 12
    six = (1500.0, 1500.0, 1400.0, 1600.0, 1600.0, 1500.0)
    params = [
        {"kp": six, "kv": 20.0, "q_weights": (1.0, 2.0), "int_kp": tuple(0.1 * (i + 1) for i in range(12))},
        {"kp": six[::-1], "kv": 25.0, "q_weights": (2.0, 1.0), "int_kp": tuple(0.2 for _ in range(12))},
    ]
    cols = {"pass": np.array([True, False]), "diverged": np.array([False, False])}
    tables.write_results(tmp_path, params, cols, grasps)
    header, *rows = _csv_rows(tmp_path / "results.csv")
    kp = [f"kp_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
    assert header[:6] == kp and header[6] == "kv" and header[7:9] == ["q_weights_arm1", "q_weights_arm2"]
    assert header[9] == "int_kp_arm1_x" and header[20] == "int_kp_arm2_rz"
    for row in rows:  # the csv module alone reads numbers: every parameter cell parses as a float
        assert all(np.isfinite(float(x)) for x in row[:21])
    assert [float(x) for x in rows[0][:6]] == list(six)
    t = pq.read_table(tmp_path / "results.parquet")
    assert t.column_names == header
    for name in header[:21]:
        assert str(t.schema.field(name).type) == "double", name
    assert t.column("kp_z").to_pylist() == [1400.0, 1600.0]


def test_gains_given_in_several_forms_are_spread_to_the_full_one():
    from objimp_jax import params
    from objimp_jax.plant import load_scene

    grasps = load_scene("dual_bar").nominal.grasps
    cols = params.gain_columns("kp", [1500.0, (1400.0, 1600.0), (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)])
    assert list(cols) == ["x", "y", "z", "rx", "ry", "rz"]
    np.testing.assert_array_equal(cols["z"], [1500.0, 1400.0, 3.0])
    np.testing.assert_array_equal(cols["rx"], [1500.0, 1600.0, 4.0])
    assert list(params.gain_columns("kv", [20.0, (10.0, 30.0)])) == ["trans", "rot"]
    assert list(params.gain_columns("kv", [20.0, 25.0])) == [""]  # a scalar gain stays one column
    inertia = params.gain_columns("ideal_inertia", [(1.0, 2.0, 3.0), ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0, 0, 4))])
    assert list(inertia)[:3] == ["xx", "xy", "xz"] and inertia["zz"].tolist() == [3.0, 4.0]
    q = params.gain_columns("q_weights", [1.0, (1.0, 3.0)], grasps)  # a number fills the per-arm form
    assert list(q) == ["arm1", "arm2"] and q["arm2"].tolist() == [1.0, 3.0]
    q = params.gain_columns("q_weights", [(1.0, 3.0), (1.0, 1.0, 1.0, 2.0, 2.0, 2.0)], grasps)  # per arm, per axis
    assert list(q)[:2] == ["arm1_x", "arm1_y"] and q["arm2_rz"].tolist() == [3.0, 2.0]
