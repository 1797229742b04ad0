"""Suites: what a report renders, planned once (:func:`plan`), run by a serial or a Dask
executor."""
