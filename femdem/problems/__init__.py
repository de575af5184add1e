"""Boundary-value problems built from the DEM, the continuum and the coupling (cases use these)."""
