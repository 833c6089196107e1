"""Stubs generated from proto/plpp.proto when the wheel is built (hatch_build.py)."""
