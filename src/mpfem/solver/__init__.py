"""Explicit central-difference solver: model assembly, kernels, step loop."""
