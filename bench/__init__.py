"""Benchmarks: `./snake bench NAME` runs bench/NAME.py as bench.NAME (docs/benchmarks.md)."""
