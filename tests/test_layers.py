"""One import package and one direction of imports.

The repository's folders map into the package ``objimp_jax`` (``pyproject.toml``); this
file reads every module's imports (top-level and inside functions) and checks that

* the core never imports a job or an interface, a job never imports an interface, and
  ``experiments`` (the base of the jobs) never imports ``tuning`` or ``bench``;
* nothing imports the folders by their repository names (``experiments``, ``tuning``,
  ``benchmarks``, ``scenes`` as top-level packages);
* no module imports or reads another module's private (``_``-prefixed) name;

and that the wheel holds the one top-level package with its data.
"""

from __future__ import annotations

import ast
import os
import pathlib
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGE_DIRS: dict[str, str] = PYPROJECT["tool"]["setuptools"]["package-dir"]

# Layer of each module, by the longest matching prefix: 0 core, 1 jobs' base, 2 jobs, 3 interfaces.
LAYERS = {
    "objimp_jax": 0,
    "objimp_jax.experiments": 1,
    "objimp_jax.tuning": 2,
    "objimp_jax.bench": 2,
    "objimp_jax.api": 3,
    "objimp_jax.cli": 3,
}
# The package's own __init__ re-exports the API lazily: it sits with the interfaces.
PACKAGE_ROOT_LAYER = 3
LAYER_NAMES = ("core", "experiments", "jobs", "interfaces")
OLD_NAMES = ("experiments", "tuning", "benchmarks", "scenes")


def layer_of(module: str) -> int:
    if module == "objimp_jax":
        return PACKAGE_ROOT_LAYER
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def package_modules() -> dict[str, pathlib.Path]:
    """Every module of the package, by dotted name, from the folders of ``package-dir``."""
    out = {}
    for pkg, folder in PACKAGE_DIRS.items():
        base = ROOT / folder
        for f in sorted(base.rglob("*.py")):
            parts = [p for p in f.relative_to(base).with_suffix("").parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


def imports_of(module: str, source: str, is_package: bool) -> list[tuple[int, str, list[str]]]:
    """(line, imported module, names taken from it) for every import in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            out.append((node.lineno, target, [a.name for a in node.names]))
    return out


def violations(sources: dict[str, tuple[str, bool]]) -> list[str]:
    """Every import in ``sources`` (module -> (source, is a package)) that breaks a rule."""
    bad = []
    for module, (source, is_pkg) in sources.items():
        me = layer_of(module)
        aliases: dict[str, str] = {}
        for line, target, names in imports_of(module, source, is_pkg):
            top = target.split(".")[0]
            where = f"{module}:{line}"
            if top in OLD_NAMES:
                bad.append(f"{where} imports {target!r} by its folder name (use objimp_jax.{target})")
                continue
            if top != "objimp_jax":
                continue
            for n in names or [target]:
                full = f"{target}.{n}" if names and f"{target}.{n}" in sources else target
                lay = layer_of(full)
                if lay > me and not (full == "objimp_jax" and not names):
                    bad.append(
                        f"{where} ({LAYER_NAMES[me]}) imports {full} ({LAYER_NAMES[lay]}), a layer above its own"
                    )
                if names and n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{where} imports the private name {n} of {target}")
                if names:
                    aliases[n] = full
        for node in ast.walk(ast.parse(source)):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and aliases[node.value.id] in sources
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                bad.append(f"{module}:{node.lineno} reads the private name {node.attr} of {aliases[node.value.id]}")
    return bad


def test_every_module_imports_downwards_only():
    mods = package_modules()
    assert {"objimp_jax.law", "objimp_jax.cli", "objimp_jax.experiments.batched", "objimp_jax.bench"} <= set(mods)
    sources = {n: (f.read_text(), f.name == "__init__.py") for n, f in mods.items()}
    assert violations(sources) == []


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        ("objimp_jax.law", "from objimp_jax.experiments import paper\n", "(core) imports objimp_jax.experiments.paper"),
        ("objimp_jax.mjx_loop", "def f():\n    from objimp_jax import cli\n", "(core) imports objimp_jax.cli"),
        ("objimp_jax.experiments.sweep", "import objimp_jax.tuning.tune\n", "(experiments) imports objimp_jax.tuning"),
        ("objimp_jax.tuning.tune", "from objimp_jax.cli import main\n", "(jobs) imports objimp_jax.cli"),
        ("objimp_jax.bench.run", "from experiments import paper\n", "by its folder name"),
        ("objimp_jax.tuning.tune", "from objimp_jax.experiments.batched import _x\n", "private name _x"),
        ("objimp_jax.tuning.tune", "from objimp_jax.experiments import batched\nbatched._y()\n", "private name _y"),
    ],
)
def test_a_wrong_import_is_caught(module, source, expected):
    sources = {n: (f.read_text(), f.name == "__init__.py") for n, f in package_modules().items()}
    sources[module] = (source, False)
    found = [v for v in violations(sources) if v.startswith(module + ":")]
    assert len(found) == 1 and expected in found[0], found


def test_relative_imports_resolve_to_their_package():
    assert imports_of("objimp_jax.bench.run", "from .common import x\n", False) == [
        (1, "objimp_jax.bench.common", ["x"])
    ]
    assert imports_of("objimp_jax.bench", "from . import run\n", True) == [(1, "objimp_jax.bench", ["run"])]


# --------------------------------------------------------------------------- the wheel


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    """The wheel, built from a copy of the source (the build writes ``build/`` beside it)."""
    src, out = tmp_path_factory.mktemp("src") / "objimp-jax", tmp_path_factory.mktemp("wheel")
    skip = shutil.ignore_patterns(".*", "build", "out", "__pycache__", "*.egg-info", "tests")
    shutil.copytree(ROOT, src, ignore=skip)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(src)],
        check=True,
        capture_output=True,
    )
    (w,) = out.glob("objimp_jax-*.whl")
    return w


@pytest.mark.slow
def test_the_wheel_installs_one_top_level_package_with_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"objimp_jax"}
    for must in (
        "objimp_jax/scenes/dual_bar.xml",
        "objimp_jax/scenes/_dual_bar_world.xml",
        "objimp_jax/experiments/configs/montecarlo_demo.toml",
        "objimp_jax/experiments/baselines/run.py",
        "objimp_jax/tuning/optim.py",
        "objimp_jax/bench/__init__.py",
        "objimp_jax/cli.py",
    ):
        assert must in names, must
    top_level = [n for n in names if n.endswith("top_level.txt")]
    if top_level:
        assert zipfile.ZipFile(wheel).read(top_level[0]).decode().split() == ["objimp_jax"]


@pytest.mark.slow
def test_the_installed_wheel_finds_its_scenes_and_not_the_folder_names(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    code = (
        "import importlib.util, pathlib, objimp_jax\n"
        "from objimp_jax.scenes import scene_path\n"
        "assert pathlib.Path(objimp_jax.__file__).is_relative_to(SITE), objimp_jax.__file__\n"
        "assert scene_path('dual_bar').is_relative_to(SITE)\n"
        "for n in ('experiments', 'tuning', 'benchmarks', 'scenes'):\n"
        "    assert importlib.util.find_spec(n) is None, n\n"
        "for n in ('objimp_jax.experiments.paper', 'objimp_jax.tuning.optim', 'objimp_jax.bench'):\n"
        "    assert importlib.util.find_spec(n).origin.startswith(SITE), n\n"
        "print('ok')\n"
    ).replace("SITE", repr(str(site)))
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_every_module_imports():
    """A module no test runs (a bench section, a developer tool) still imports."""
    import importlib

    for name in package_modules():
        importlib.import_module(name)


def test_ci_runs_the_readmes_test_command_unchanged():
    """README's quick start has two commands (install + reproduce, install + tests); .ci/run
    runs the second as it is written there."""
    readme = (ROOT / "README.md").read_text()
    quick = readme[readme.index("## Quick start") : readme.index("\n## ", readme.index("## Quick start") + 1)]
    commands = [b.strip() for b in quick.split("```bash\n")[1:]]
    commands = [c[: c.index("```")].strip() for c in commands]
    assert len(commands) == 2 and "objimp reproduce" in commands[0] and "pytest" in commands[1]
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line and not line.startswith("#")]
    assert commands[1] in ci
