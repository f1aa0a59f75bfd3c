"""The command line: user mistakes end in one line and exit code 2, before anything runs."""

from __future__ import annotations

import pytest

from objimp_jax import cli
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import load_scene


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["reproduce", "fig9", "--out", "OUT"], "unknown experiment 'fig9'; known: fig4, fig4-rot, fig5"),
        (["reproduce", "fig4", "--out", "OUT", "--engine", "bullet"], "unknown engine 'bullet'"),
        (["reproduce", "fig4", "--out", "OUT", "--coulomb", "-1"], "coulomb_scale must be a non-negative number"),
        (["reproduce", "fig4", "--out", "OUT", "--coulomb", "nan"], "coulomb_scale must be a non-negative number"),
        (["reproduce", "--out", "OUT", "--scene", "dual_bar_scale_hard_pad"], "--scene: name one experiment"),
        (
            ["reproduce", "fig5", "--out", "OUT", "--scene", "dual_bar"],
            "fig5 runs on dual_bar_scale, dual_bar_scale_hard_pad",
        ),
        (["bench", "--impact", "--impact-duration", "0"], "--impact-duration: expected a positive number"),
    ],
)
def test_user_mistakes_are_one_line_errors(argv, needle, capsys, tmp_path):
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("objimp: error: ") and needle in err and "\n" not in err
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_unknown_scene_is_named():
    from objimp_jax.scenes import known_scenes

    known = ", ".join(known_scenes())
    assert {"dual_bar", "dual_bar_scale", "triple_rigid", "aloha_bar"} <= set(known_scenes())
    with pytest.raises(ObjimpError, match=f"unknown scene 'tri_bar'; known scenes: {known}$"):
        load_scene("tri_bar")


def test_single_arm_scene_is_refused_for_the_law():
    with pytest.raises(ObjimpError, match="the coordination law needs at least 2"):
        load_scene("puma560")


def test_cli_runs_float32_matrix_products_at_full_precision_and_leaves_jax_as_it_was(tmp_path, monkeypatch):
    """While a command runs, JAX is the CLI's (full-precision float32 products; x64 off for
    a float32 reproduction); when it returns, refused or not, JAX's settings are the
    caller's again (a notebook's, the rest of a test session's)."""
    import jax

    from objimp_jax.experiments import paper

    seen = []
    real_get = paper.get

    def get(name):  # the first thing reproduce does after configuring JAX
        seen.append((jax.config.jax_enable_x64, jax.config.jax_default_matmul_precision))
        return real_get(name)

    monkeypatch.setattr(paper, "get", get)
    monkeypatch.delenv("JAX_DEFAULT_MATMUL_PRECISION", raising=False)
    before = jax.config.jax_enable_x64, jax.config.jax_default_matmul_precision
    try:
        for x64, precision in ((True, None), (False, "bfloat16"), (True, "highest")):
            jax.config.update("jax_enable_x64", x64)
            jax.config.update("jax_default_matmul_precision", precision)
            for prec, x64_in_run in (("float32", False), ("float64", True)):
                seen.clear()
                argv = ["reproduce", "fig9", "--precision", prec, "--out", str(tmp_path / "o")]
                assert cli.main(argv) == 2  # refused, after configuring
                assert seen == [(x64_in_run, "highest")]
                assert (jax.config.jax_enable_x64, jax.config.jax_default_matmul_precision) == (x64, precision)
    finally:
        jax.config.update("jax_enable_x64", before[0])
        jax.config.update("jax_default_matmul_precision", before[1])
