"""Benchmark cases and helper scripts (installed with the package as ``fleet.bench_data``)."""
