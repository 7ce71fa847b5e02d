"""Helpers shared by the package's components."""
