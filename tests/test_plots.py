"""Every figure marks the paper's bounds on the panel they belong to, with the pass
fraction (Monte Carlo, sweep) or the run's verdict (reproduce)."""

from __future__ import annotations

import pathlib
import types

import matplotlib.pyplot as plt
import numpy as np

from objimp_jax import metrics
from objimp_jax.experiments import config, montecarlo, paper, plots, sweep, tables

DATA = pathlib.Path(__file__).resolve().parent / "data" / "fig4_trajectory.npz"


def _free_cols(n: int = 3) -> dict[str, np.ndarray]:
    pos = np.array([[1e-5, 2e-5, 5e-4], [1e-5, 2e-5, 2e-3], [1e-5, 2e-5, 8e-4]])[:n]
    return tables.flat_columns({
        "pos_err_max_m": pos,
        "int_force_max_N": np.array([[0.1, 0.5, 0.1], [0.2, 1.5, 0.1], [0.1, 0.3, 0.1]])[:n],
        "rot_err_max_rad": np.array([1e-4, 2e-4, 3e-4])[:n],
        "pass_pos_err": pos.max(-1) < metrics.POS_ERR_BOUND,
        "pass": pos.max(-1) < metrics.POS_ERR_BOUND,
        "diverged": np.array([False, False, True])[:n],
    })  # fmt: skip


def _marks(ax) -> tuple[list[float], list[str]]:
    """The red bound lines (their x or y) and the texts of a panel."""
    red = [ln for ln in ax.lines if ln.get_color() == "tab:red" and ln.get_linestyle() == "--"]
    at = [float(np.unique(ln.get_xdata())[0]) if len(np.unique(ln.get_xdata())) == 1 else float(ln.get_ydata()[0])
          for ln in red]  # fmt: skip
    return at, [t.get_text() for t in ax.texts]


def test_each_monte_carlo_cdf_panel_marks_its_bound_and_pass_fraction():
    fig = montecarlo.cdf_figure("free", _free_cols())
    panels = {ax.get_title(): ax for ax in fig.axes if ax.get_title()}
    at, texts = _marks(panels["pos_err_max_m_z"])
    # 5e-4 passes, 2e-3 does not, 8e-4 is under the bound but its world diverged: 1 of 3.
    assert at == [metrics.POS_ERR_BOUND] and texts == ["pass 33.3 %"]
    at, texts = _marks(panels["int_force_max_N_y"])
    assert at == [metrics.INT_FORCE_BOUND] and texts == ["pass 33.3 %"]
    assert _marks(panels["pos_err_max_m_x"])[1] == ["pass 66.7 %"]
    assert _marks(panels["rot_err_max_rad"]) == ([], [])  # no bound of the paper
    assert panels["pos_err_max_m_z"].get_xscale() == "linear" and panels["pos_err_max_m_x"].get_xscale() == "log"
    plt.close(fig)


def test_sweep_panels_mark_their_bound_and_pass_fraction():
    text = 'experiment = "fig4"\nduration = 0.1\n[axes]\nobject_mass_scale = [0.9, 1.0, 1.1]\n'
    cfg = config.parse_sweep(config.tomllib.loads(text))
    fig = sweep.sweep_figure(cfg, "free", _free_cols())
    at, texts = _marks(fig.axes[0])
    assert at == [metrics.POS_ERR_BOUND] and texts == ["pass 33.3 %"]
    assert _marks(fig.axes[1]) == ([metrics.INT_FORCE_BOUND], ["pass 33.3 %"])
    plt.close(fig)
    grid = 'experiment = "fig4"\nduration = 0.1\n[axes]\nobject_mass_scale = [0.9, 1.1]\nkv = [10.0, 20.0]\n'
    cfg = config.parse_sweep(config.tomllib.loads(grid))
    cols = _free_cols(3)
    cols = {k: np.concatenate([v, v[:1]]) for k, v in cols.items()}  # 4 configurations
    fig = sweep.sweep_figure(cfg, "free", cols)
    assert "(bound < 0.001, pass 50.0 %)" in fig.axes[0].get_title()  # the diverged world fails
    assert [t.get_text() for t in fig.axes[0].texts] == ["✓", "✗", "✗", "✓"]
    plt.close(fig)


def test_the_reproduce_figure_marks_each_bound_with_the_runs_verdict():
    with np.load(DATA) as z:
        rec = types.SimpleNamespace(**{k: z[k] for k in z.files})
    if not hasattr(rec, "grasp_wrench_cmd_w"):  # fig4 commands no squeeze
        rec.grasp_wrench_cmd_w = np.zeros_like(rec.grasp_wrench_w)
    m = {"pos_err_max_m": np.array([1e-6, 1e-6, 7.5e-6]), "pass_pos_err": True,
         "int_force_max_N": np.array([0.01, 0.1, 0.0]), "pass_int_force": True, "pass": True}  # fmt: skip
    fig = plots.experiment_figure(paper.get("fig4"), rec, m)
    pos, force = fig.axes[1], fig.axes[2]
    assert _marks(pos) == ([1e3 * metrics.POS_ERR_BOUND, -1e3 * metrics.POS_ERR_BOUND], ["peak 0.0075 mm: pass"])
    assert _marks(force)[1] == ["peak 0.1 N: pass"]
    assert _marks(fig.axes[0]) == ([], [])  # the position itself has no bound
    plt.close(fig)


def test_every_bounded_metric_column_knows_its_bound():
    assert plots.bound_of("pos_err_max_m_y") == (metrics.POS_ERR_BOUND, "<")
    assert plots.bound_of("held_after_contact_s") == (metrics.HOLD_AFTER_CONTACT, ">=")
    assert plots.bound_of("contact_force_err_max_N") == (metrics.FORCE_TOL, "<")
    assert plots.bound_of("rot_err_max_rad") is None and plots.bound_of("t_first_contact_s") is None
    np.testing.assert_array_equal(plots.passes([0.5, 1.0, np.nan], 1.0, "<"), [True, False, False])
