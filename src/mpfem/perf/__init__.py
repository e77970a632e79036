"""Performance measurement: the benchmark suite behind ``mpfem bench`` (see docs/performance.md).

Nothing in this package asserts a time; it measures, prints and writes JSON.
"""
