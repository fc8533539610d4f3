"""Benchmarks: ``python -m eco.bench <name> [options]``. They print their figures; nothing is asserted."""
