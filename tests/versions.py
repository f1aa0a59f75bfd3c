"""The dependency versions: write the lock files again, or run the suite on the newest
releases that ``pyproject.toml``'s ranges admit (README, "Versions"; tests/README.md).

    python tests/versions.py lock      # requirements.lock, requirements-test.lock from pyproject.toml
    python tests/versions.py newest    # a fresh venv with the newest admitted releases, then the suite

``lock`` resolves with uv (installed into a temporary venv) for CPython 3.11 on x86-64
Linux, every file's hash included: ``requirements-test.lock`` from the project and its
``test`` extra, ``requirements.lock`` (the runtime set) constrained to it, so the two agree
on every package they share. ``newest`` ignores the locks: what a user gets from
``pip install objimp-jax`` today, the versions it ran on printed first.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import subprocess
import sys
import tempfile
import venv

ROOT = pathlib.Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements.lock"
TEST_LOCK = ROOT / "requirements-test.lock"
HEADER = (
    "# {what}, pinned with every file's hash: what README's commands install (pyproject.toml keeps\n"
    "# the ranges). Written by `python tests/versions.py lock`; do not edit by hand.\n"
)
TARGET = ["--python-version", "3.11", "--python-platform", "x86_64-manylinux_2_28"]
# Extras that a locked package's dependants ask of it, written on its pin: in hash-checking
# mode, pip before 23.3 (Python 3.11's venv brings 23.2) refuses an extra whose candidates
# are not pinned (mujoco-mjx asks for mujoco-core[rendering]) once a newer release exists.
PINNED_EXTRAS = {"mujoco-core": "rendering"}


def _venv(where: pathlib.Path) -> pathlib.Path:
    venv.EnvBuilder(with_pip=True).create(where)
    return where / "bin"


def _run(*cmd: str | pathlib.Path) -> None:
    print("+", " ".join(map(str, cmd)), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT)


def _pin_extras(text: str) -> str:
    """The lock with each of PINNED_EXTRAS' packages pinned together with its extras."""
    for name, extras in PINNED_EXTRAS.items():
        text = re.sub(rf"^{re.escape(name)}(\[[^\]]*\])?==", f"{name}[{extras}]==", text, flags=re.M)
    return text


def lock() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        bin_ = _venv(tmp / "uv")
        _run(bin_ / "pip", "install", "-q", "uv")
        uv = bin_ / "uv"
        for out, extra, what in (
            (TEST_LOCK, ["--extra", "test"], "The project's dependencies and its test extra"),
            (LOCK, ["-c", TEST_LOCK], "The project's dependencies"),
        ):
            raw = tmp / out.name
            if out.exists():  # uv keeps an existing output's pins where they still resolve: a re-lock moves
                raw.write_text(out.read_text())  # only what the change of pyproject.toml makes move
            _run(uv, "pip", "compile", "pyproject.toml", *extra, *TARGET, "--generate-hashes", "--no-header",
                 "--no-annotate", "-o", raw)  # fmt: skip
            out.write_text(HEADER.format(what=what) + _pin_extras(raw.read_text()))
            print(f"wrote {out.name}")
    return 0


def newest(pytest_args: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        bin_ = _venv(pathlib.Path(tmp) / "venv")
        _run(bin_ / "pip", "install", "-q", "--upgrade", "-e", ".[test]")
        _run(bin_ / "pip", "freeze", "--exclude-editable")
        r = subprocess.run([str(bin_ / "python"), "-m", "pytest", "-q", *pytest_args], cwd=ROOT)
    return r.returncode


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("lock", "newest"))
    p.add_argument("pytest_args", nargs="*", help="newest: arguments passed on to pytest")
    args = p.parse_args()
    return lock() if args.what == "lock" else newest(args.pytest_args)


if __name__ == "__main__":
    sys.exit(main())
