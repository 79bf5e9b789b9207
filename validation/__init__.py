"""Validation of the particle method: references, checks, scenes and the report."""
