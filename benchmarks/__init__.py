"""Benchmarks of the closed loop (``objimp bench``): see ``benchmarks/bench.py`` and ``BENCHMARKS.md``."""
