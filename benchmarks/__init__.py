"""Benchmarks: each script prints the figures docs/benchmarks.md quotes. Run as `python -m benchmarks.<name>`."""
