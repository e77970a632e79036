"""Histories (HDF5), field output (VTU), checkpoints."""
