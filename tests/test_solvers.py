"""Named solver settings, the solver check's verdicts, and each experiment's setting held to
the committed check."""

from __future__ import annotations

import json
import pathlib

import jax.numpy as jnp
import pytest

from objimp_jax import mjx_loop, solvers
from objimp_jax.bench import solver_check as sc
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results"


def test_a_setting_sets_the_solver_options_and_an_unknown_one_is_refused():
    mx, _ = mjx_loop.mjx_home(load_scene("dual_bar", coulomb_scale=0.0), jnp.float64)
    assert solvers.solver_settings(mx)["iterations"] == 100 and solvers.solver_settings(mx)["ls_iterations"] == 50
    one = solvers.solver_settings(solvers.apply_solver(mx, "newton1"))
    assert (one["iterations"], one["ls_iterations"]) == (1, 1)
    assert solvers.apply_solver(mx, "default") is mx
    quiet = solvers.solver_settings(solvers.apply_options(mx, {"disable": ["sensor"]}))
    assert quiet["disabled"] == ["sensor"]
    with pytest.raises(ObjimpError, match="unknown solver setting 'speed'; known: default, newton1"):
        solvers.check_solver("speed")
    assert solvers.CANDIDATES[0] == "newton1" and set(solvers.CANDIDATES) < set(solvers.SOLVERS)


def _cell(values: dict, passes: bool = True, controls: list | None = None) -> dict:
    nominal = {
        "pos_err_max_m": [0.0, 0.0, values.get("pos", 5e-6)],
        "int_force_max_N": [0.0, values.get("f", 0.1), 0.0],
        "pass": passes,
        "pass_pos_err": passes,
        "diverged": False,
    }
    return {"nominal": nominal, "controls": controls or [], "run_s": 1.0}


def test_verdicts_pick_the_cheapest_candidate_that_agrees_in_both_precisions():
    ref64 = _cell({})
    ref32 = _cell({}, controls=[_cell({"f": 0.13})["nominal"], _cell({"f": 0.07})["nominal"]])  # floor 3 x 0.03 of 1 N
    cells = {("fig4", "float64", "default"): ref64, ("fig4", "float32", "default"): ref32}
    # newton1: float64 off by 2 % of the bound (too much); newton1_ls4: 0.5 % in float64 and
    # 0.02 in float32 (inside the floor of 0.09); the others agree too but cost more.
    cells[("fig4", "float64", "newton1")] = _cell({"f": 0.12})
    cells[("fig4", "float32", "newton1")] = _cell({"f": 0.1})
    cells[("fig4", "float64", "newton1_ls4")] = _cell({"f": 0.105})
    cells[("fig4", "float32", "newton1_ls4")] = _cell({"f": 0.12})
    for s in solvers.CANDIDATES[2:]:
        cells[("fig4", "float64", s)] = _cell({})
        cells[("fig4", "float32", s)] = _cell({})
    v = sc.verdicts(cells, "fig4")
    assert not v["candidates"]["newton1"]["agrees_float64"] and v["candidates"]["newton1"]["agrees_float32"]
    assert v["candidates"]["newton1_ls4"]["agrees"] and v["setting"] == "newton1_ls4"
    assert v["noise_floor_float32"]["int_force_max_N"] == pytest.approx(3 * 0.03)
    assert v["noise_floor_float32"]["pos_err_max_m"] == sc.F32_MIN  # the control did not move it
    cells[("fig4", "float32", "newton1_ls4")] = _cell({"f": 0.2})  # past the floor
    assert sc.verdicts(cells, "fig4")["setting"] == "newton2_ls4"
    cells[("fig4", "float32", "newton1_ls4")] = _cell({"f": 0.12})
    # a changed pass flag disagrees whatever the numbers
    cells[("fig4", "float64", "newton1_ls4")] = _cell({"f": 0.105}, passes=False)
    assert sc.verdicts(cells, "fig4")["setting"] == "newton2_ls4"
    # none agrees: the default stays
    for s in solvers.CANDIDATES:
        cells[("fig4", "float64", s)] = _cell({"pos": 1e-3})
    assert sc.verdicts(cells, "fig4")["setting"] == "default"


def _committed_checks() -> dict[str, str]:
    """Each experiment's setting in the committed solver checks (the newest file first)."""
    settings: dict[str, str] = {}
    for f in sorted(RESULTS.glob("*solver-check*.json"), reverse=True):
        doc = json.loads(f.read_text())
        for name, s in doc.get("settings", {}).items():
            settings.setdefault(name, s)
    return settings


def test_each_experiment_runs_the_setting_its_committed_solver_check_chose():
    checked = _committed_checks()
    for name, exp in paper.EXPERIMENTS.items():
        expected = checked.get(name, "default")  # an unchecked experiment keeps MJX's default solver
        assert exp.solver == expected, (name, exp.solver, expected)
        assert paper.SOLVER_SETTINGS.get(name, "default") == expected


def test_the_check_stops_an_experiment_at_its_first_agreeing_candidate(monkeypatch, tmp_path):
    # Fake cells: fig4 agrees with newton1 in both precisions; fig4-rot disagrees with newton1 and
    # newton1_ls4 in float64 (so neither runs in float32) and agrees with newton2_ls4.
    ran: list[tuple[str, str, str]] = []

    def fake(name, prec, s):
        ran.append((name, prec, s))
        off = name == "fig4-rot" and s in ("newton1", "newton1_ls4")
        controls = [_cell({"f": 0.13})["nominal"]] if s == "default" else None
        return {**_cell({"f": 0.2 if off else 0.1}, controls=controls), "compile_s": 0.0}

    monkeypatch.setattr(sc, "run_cell", fake)
    monkeypatch.setattr(sc, "log", lambda *a: None)
    doc = sc.solver_check(tmp_path / "check.json", ["fig4", "fig4-rot"])
    assert doc["settings"] == {"fig4": "newton1", "fig4-rot": "newton2_ls4"}
    assert ("fig4", "float64", "newton1_ls4") not in ran and ("fig4-rot", "float32", "newton1") not in ran
    assert ("fig4-rot", "float32", "newton2_ls4") in ran and ("fig4-rot", "float64", "newton4_ls8") not in ran
    assert doc["not_run"]["fig4-rot/float32/newton1"] == "disagrees in float64"
    assert doc["not_run"]["fig4/newton4_ls8"] == "a cheaper setting agrees"
    # resumed: the written cells are read back, nothing runs again
    ran.clear()
    assert sc.solver_check(tmp_path / "check.json", ["fig4", "fig4-rot"])["settings"] == doc["settings"] and not ran
    # the document from the cells done, running nothing: the missing ones listed
    part = sc.solver_check(tmp_path / "check.json", ["fig4", "fig5"], run=False)
    assert not ran and part["settings"] == {"fig4": "newton1", "fig5": "default"}
    assert part["not_run"]["fig5/float64/default"].startswith("not run")
    # every candidate on request
    full = sc.solver_check(tmp_path / "full.json", ["fig4"], all_candidates=True)
    assert ("fig4", "float32", "newton4_ls8") in ran and full["settings"] == {"fig4": "newton1"}
