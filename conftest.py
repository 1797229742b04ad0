"""Doctest collection: the modules that build on a chosen Mitsuba variant (they import
Mitsuba at module level, after reference.variant.choose) hold no doctests; skip importing
them at collection."""

collect_ignore = ["reference/integrators/vl_volpath.py", "reference/integrators/majorants.py"]
