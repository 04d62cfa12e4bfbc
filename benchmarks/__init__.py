"""The benchmarks of gazewoz: `python -m benchmarks` runs them all (see benchmarks/__main__.py)."""
