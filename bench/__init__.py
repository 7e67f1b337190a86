"""Benchmarks: `make bench` (python -m bench) runs every bench/bench_*.py module's main()."""
