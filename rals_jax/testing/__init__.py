"""Slow, obvious references the fast code is tested against (not used at run time)."""
