"""Benchmarks: `make bench` runs `python -m gibake.bench.ao_bench`."""
