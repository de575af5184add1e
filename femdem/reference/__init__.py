"""Verification and benchmark scenes shared by the tests and the cases (one function per scene)."""
