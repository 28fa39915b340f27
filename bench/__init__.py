"""Benchmarks: `make bench` runs `python -m gibake.bench.ao_bench` then `gibake.bench.gi_bench`
(`make bench-gi` only the latter); shared pieces in bench.common."""
