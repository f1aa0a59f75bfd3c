"""Golden values of the short runs (``tests/golden.json``): what they are, how they are
measured, and the command that writes them again.

Each case is one short experiment of :mod:`shared` run through the API a user calls
(:func:`objimp_jax.api.run`, ``objimp reproduce``'s path) on one engine, float64; a few
are the paper's law's baselines (``Gains.variant``) on the short fig4. Its key metrics
(:func:`key_metrics`: the paper's bounds, the pass flags, where the object ended) are
compared with the committed values by ``tests/test_golden.py``.

Tolerances, per component of every metric. The runs are deterministic: run again in one
process they repeat bit for bit (measured, and written as ``repeat`` spread). What changes
them is rounding: how XLA compiles the same program (the tests compile with cheap settings,
``tests/conftest.py``, users with XLA's defaults), the MuJoCo release (every release that
the lock and ``pyproject.toml``'s ranges admit, measured with ``--python``), and the CPU.
The spread of a component is the largest difference between those runs; its tolerance is
``SPREAD_FACTOR`` times that, and never below ``FLOOR_REL`` of the metric's largest
component (plus ``FLOOR_ABS``), so that a component at rounding level still allows for
another machine's rounding of the whole vector. A component whose spread exceeds
``UNSTABLE_REL`` of its value is listed as ``unstable``: rounding decides it, so it is no
golden value (tests/README.md says what the tests hold such a value to).

Regenerate (about 5 minutes on a 2-core CPU per XLA setting and interpreter)::

    python tests/golden.py                                   # every case
    python tests/golden.py --only tri-frictionless-push      # one experiment's cases, the rest kept
    python tests/golden.py --python OTHER_VENV/bin/python    # spreads across another MuJoCo release too

``--only`` takes experiment names (every engine of each) or ``name/engine`` cases;
``--python`` takes interpreters of other environments with the project installed (each
measured with the tests' compile settings; their versions are written beside the values).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
GOLDEN = HERE / "golden.json"
SPREAD_FACTOR = 4.0
FLOOR_REL = 1e-9
FLOOR_ABS = 1e-15
UNSTABLE_REL = 0.25
XLA = ("fast", "default")  # OBJIMP_TEST_XLA: the tests' compile settings, XLA's defaults

# (experiment, engine): every shipped experiment; MJX where a test needs the program anyway
# (the README's fig4 and one program per scene below), the C engine for all.
EXPERIMENT_CASES = (
    ("fig4", "mjx"), ("fig4", "c"), ("fig4-rot", "mjx"), ("fig4-rot", "c"),
    ("fig5", "mjx"), ("fig5", "c"), ("fig5-slide", "c"),
    ("tri-mixed", "mjx"), ("tri-mixed", "c"), ("tri-rigid", "c"), ("tri-point", "c"),
    ("tri-frictionless", "c"), ("tri-frictionless-push", "c"), ("aloha-descent", "c"), ("aloha-press", "c"),
    ("panda-descent", "c"), ("panda-press", "c"),
)  # fmt: skip
# The baselines on the short fig4 (C engine); "object_impedance" is fig4/c itself.
VARIANT_CASES = (("variant-symmetric", "c"), ("variant-master_slave", "c"), ("variant-no_distribution", "c"))
CASES = EXPERIMENT_CASES + VARIANT_CASES


def group(name: str) -> str:
    """The xdist group of a case: its scene's (tests/README.md)."""
    if name.startswith("variant-"):
        return "dual_bar"
    import shared

    return shared.experiment(name).scene


def case_id(name: str, engine: str) -> str:
    return f"{name}/{engine}"


def result_of(name: str, engine: str) -> dict[str, Any]:
    """The run of a case (cached for the session by :mod:`shared`)."""
    import shared

    if name.startswith("variant-"):
        return shared.variant_run(name.removeprefix("variant-"))
    return shared.run(name, engine)


def key_metrics(result: dict[str, Any]) -> dict[str, Any]:
    """The compared numbers of one run: the paper's bounds and their flags (numbers as
    lists of floats, flags as bools) and the object's final position (m) and orientation."""
    out: dict[str, Any] = {}
    for k, v in result["metrics"].items():
        v = np.asarray(v)
        out[k] = bool(v) if v.dtype == bool else (float(v) if v.ndim == 0 else [float(x) for x in v])
    rec = result["rollout"].records
    out["final_obj_pos_m"] = [float(x) for x in np.asarray(rec.obj_pos[-1])]
    out["final_obj_quat"] = [float(x) for x in np.asarray(rec.obj_quat[-1])]
    return out


def measure(cases: list[tuple[str, str]]) -> dict[str, dict[str, Any]]:
    """Key metrics of ``cases`` in this process: ``{case: {"metrics": ..., "repeat": ...}}``.
    The MJX cases run twice (the second on the compiled program): ``repeat`` is the
    largest difference (``None`` for the C engine's, run once; its loop is the same
    deterministic code on a deterministic engine)."""
    import shared

    out = {}
    for name, engine in cases:
        a = key_metrics(result_of(name, engine))
        repeat = None
        if engine == "mjx":
            shared.forget_runs()
            repeat = difference(a, key_metrics(result_of(name, engine)))
        out[case_id(name, engine)] = {"metrics": a, "repeat": repeat}
    return out


def difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Per metric, the absolute difference of each component (a float, or a list for a
    vector; 0 where either is not finite) or, for a flag, whether they differ."""
    out = {}
    for k, v in a.items():
        if isinstance(v, bool):
            out[k] = v != b[k]
            continue
        d = np.abs(np.subtract(v, b[k]))
        d = np.where(np.isfinite(d), d, 0.0)
        out[k] = float(d) if d.ndim == 0 else [float(x) for x in d]
    return out


def largest(*spreads: Any) -> Any:
    """The componentwise largest of several spreads of one metric (``None`` entries skipped)."""
    got = [np.asarray(s, float) for s in spreads if s is not None]
    m = np.max(got, axis=0) if got else np.asarray(0.0)
    return float(m) if m.ndim == 0 else [float(x) for x in m]


def tolerance(value: Any, spread: Any) -> Any:
    """Per component: ``SPREAD_FACTOR`` times its spread, at least ``FLOOR_REL`` of the
    metric's largest component plus ``FLOOR_ABS`` (a float, or a list for a vector)."""
    v = np.asarray(value, float)
    scale = float(np.max(np.abs(v))) if np.all(np.isfinite(v)) else 0.0
    t = np.maximum(SPREAD_FACTOR * np.asarray(spread, float), FLOOR_REL * scale + FLOOR_ABS)
    return float(t) if t.ndim == 0 else [float(x) for x in t]


def unstable(value: Any, spread: Any) -> list[int]:
    """Indices of the components (``[0]`` for a scalar) whose spread exceeds
    ``UNSTABLE_REL`` of their value and the floor: values rounding decides."""
    v = np.atleast_1d(np.asarray(value, float))
    sp = np.atleast_1d(np.asarray(spread, float))
    floor = np.asarray(tolerance(value, 0.0))
    return [int(i) for i in np.nonzero((sp > UNSTABLE_REL * np.abs(v)) & (SPREAD_FACTOR * sp > floor))[0]]


def versions() -> dict[str, str]:
    """The versions and the CPU this process measures with."""
    from objimp_jax import backends
    from objimp_jax.backends import cpu_model

    return {**backends.versions(), "cpu": cpu_model()}


def _measure_in_subprocess(cases: list[tuple[str, str]], xla: str, python: str = sys.executable) -> dict[str, Any]:
    env = {**os.environ, "OBJIMP_TEST_XLA": xla}
    env.pop("OBJIMP_CACHE_DIR", None)
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); import conftest, golden; "
        "doc = golden.measure([tuple(c) for c in json.loads(sys.argv[2])]); "
        "conftest.pytest_unconfigure(None); "
        "print('GOLDEN ' + json.dumps({'cases': doc, 'versions': golden.versions()}))"
    )
    r = subprocess.run([python, "-c", code, str(HERE), json.dumps(cases)], env=env, capture_output=True, text=True)
    if r.returncode:
        sys.exit(r.stderr[-4000:])
    line = next(x for x in r.stdout.splitlines() if x.startswith("GOLDEN "))
    return json.loads(line.removeprefix("GOLDEN "))


def _settle(entry: dict[str, Any], k: str) -> None:
    """Metric ``k``'s tolerance and unstable components from its recorded spread: a flag
    that flipped in any run is unstable; a number's spread is its runs' and repeats' largest."""
    v, spread = entry["metrics"][k], entry["spread"][k]
    if isinstance(v, bool):
        bad = [0] if any(spread["flips"]) else []
    else:
        s = largest(*spread["runs"], spread["repeat"])
        entry["tolerance"][k] = tolerance(v, s)
        bad = unstable(v, s)
    if bad:
        entry["unstable"][k] = bad
    else:
        entry["unstable"].pop(k, None)


def fold(path: pathlib.Path, measured_on: dict[str, str]) -> int:
    """Fold the values of another golden file (another machine's, or written before on
    other versions) into ``golden.json`` as one more run: each component's spread becomes
    the larger of its own and its difference from that file's, the tolerance and the
    unstable components follow. Runs nothing."""
    doc, other = json.loads(GOLDEN.read_text()), json.loads(path.read_text())
    for cid, entry in doc["cases"].items():
        if cid not in other.get("cases", {}) or "unstable" not in entry:  # not measured in this format yet
            continue
        diff = difference(entry["metrics"], other["cases"][cid]["metrics"])
        for k, v in entry["metrics"].items():
            entry["spread"][k]["flips" if isinstance(v, bool) else "runs"].append(diff[k])
            _settle(entry, k)
        entry["versions"].append(measured_on)
        print(f"{cid}: unstable {entry['unstable'] or 'none'}")
    GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"folded {path} into {GOLDEN.relative_to(HERE.parent)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="write tests/golden.json again (see this module's docstring)")
    p.add_argument("--only", nargs="+", default=None, help="experiment names or name/engine cases")
    p.add_argument("--python", nargs="+", default=[], help="interpreters of other environments (other releases)")
    p.add_argument("--fold", default=None, metavar="GOLDEN_JSON", help="fold another golden.json in, run nothing")
    p.add_argument("--fold-versions", default="{}", help="with --fold: JSON of the versions and CPU it was measured on")
    args = p.parse_args(argv)
    if args.fold:
        return fold(pathlib.Path(args.fold), json.loads(args.fold_versions))
    cases = list(CASES)
    if args.only:
        cases = [c for c in cases if c[0] in args.only or case_id(*c) in args.only]
        if not cases:
            return f"--only {' '.join(args.only)}: no such case; known: {', '.join(case_id(*c) for c in CASES)}"
    # One process per scene and setting, two side by side: the tests' XLA settings (what
    # they see), XLA's own, and the tests' settings under every other interpreter.
    groups: dict[str, list[tuple[str, str]]] = {}
    for c in cases:
        groups.setdefault(group(c[0]).split("_")[0] if c[0].startswith("tri-") else group(c[0]), []).append(c)
    runs = [*((xla, sys.executable) for xla in XLA), *((XLA[0], py) for py in args.python)]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        jobs = {(i, g): pool.submit(_measure_in_subprocess, cs, xla, py) for i, (xla, py) in enumerate(runs)
                for g, cs in groups.items()}  # fmt: skip
        done = {k: f.result() for k, f in jobs.items()}
    measured = [{k: v for (i, _), r in done.items() if i == j for k, v in r["cases"].items()} for j in range(len(runs))]
    measured_versions = [next(r["versions"] for (i, _), r in done.items() if i == j) for j in range(len(runs))]
    doc = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    doc["about"] = (
        "Golden values of tests/test_golden.py (see tests/golden.py for what they are and how the tolerances are "
        "set); regenerate: python tests/golden.py [--only NAME ...] [--python OTHER_VENV/bin/python]"
    )
    doc["rule"] = {
        "spread_factor": SPREAD_FACTOR, "floor_rel": FLOOR_REL, "floor_abs": FLOOR_ABS, "unstable_rel": UNSTABLE_REL,
    }  # fmt: skip
    doc.pop("versions", None)
    doc.setdefault("cases", {})
    tests = measured[0]
    for name, engine in cases:
        cid = case_id(name, engine)
        t = tests[cid]
        others = [difference(t["metrics"], m[cid]["metrics"]) for m in measured[1:]]
        entry = {"metrics": t["metrics"], "spread": {}, "tolerance": {}, "unstable": {}, "versions": measured_versions}
        for k, v in t["metrics"].items():
            if isinstance(v, bool):
                entry["spread"][k] = {"flips": [o[k] for o in others]}
            else:
                repeats = [r[k] for r in (t["repeat"], *(m[cid]["repeat"] for m in measured[1:])) if r is not None]
                entry["spread"][k] = {"runs": [o[k] for o in others], "repeat": largest(*repeats) if repeats else None}
            _settle(entry, k)
        doc["cases"][cid] = entry
        flips = sorted({k for o in others for k, v in o.items() if isinstance(v, bool) and v})
        print(f"{cid}: unstable {entry['unstable'] or 'none'}" + (f"; flags that differ: {flips}" if flips else ""))
    doc["cases"] = {case_id(*c): doc["cases"][case_id(*c)] for c in CASES if case_id(*c) in doc["cases"]}
    GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {GOLDEN.relative_to(HERE.parent)} ({len(cases)} cases)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
