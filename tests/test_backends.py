"""MJX imported without its lines about optional backends, and ``objimp -v`` naming the
backends in use."""

from __future__ import annotations

import sys

from objimp_jax import backends, cli


def test_only_the_lines_about_absent_optional_backends_are_held_back(tmp_path, monkeypatch, capsys):
    (tmp_path / "noisy_backend_demo.py").write_text(
        "print(\"Failed to import warp: No module named 'warp'\")\n"
        "print(\"Failed to import mujoco_warp: No module named 'warp'\")\n"
        "print('Failed to import warp: libcuda.so.1: cannot open shared object file')\n"  # installed, broken
        "print('something else the module prints')\n"
        "VALUE = 3\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(backends, "not_installed", [])
    mod = backends.import_quietly("noisy_backend_demo")
    assert mod.VALUE == 3
    assert capsys.readouterr().out.splitlines() == [
        "Failed to import warp: libcuda.so.1: cannot open shared object file",
        "something else the module prints",
    ]
    assert backends.not_installed == ["warp", "mujoco_warp"]
    sys.modules.pop("noisy_backend_demo")


def test_mjx_is_the_package_and_the_core_uses_it():
    from mujoco import mjx

    from objimp_jax import mjx_loop

    assert backends.mjx is mjx and mjx_loop.mjx is mjx


def test_verbose_names_the_backends(capsys, tmp_path):
    assert cli.main(["reproduce", "fig9", "--out", str(tmp_path / "o"), "-v"]) == 2  # -v after the command too
    first, second = capsys.readouterr().err.strip().splitlines()
    assert first.startswith("objimp: JAX ") and " on cpu " in first and "MJX " in first and "MuJoCo " in first
    assert "with its jax implementation" in first
    assert second.startswith("objimp: error: unknown experiment")
    assert cli.main(["reproduce", "fig9", "--out", str(tmp_path / "o")]) == 2  # quiet without -v
    assert capsys.readouterr().err.strip().splitlines()[0].startswith("objimp: error:")
