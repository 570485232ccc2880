"""Benchmark scripts (run as ``python benchmarks/<name>.py``) and the suite entry point ``python -m benchmarks``."""
