"""The error-against-frame-time Pareto front: which methods no other method beats on both.

A point (frame time t, error e) is on the front if no other point has t' ≤ t and e' ≤ e with
one of them strictly smaller. A method (a curve of points: slice counts, spp) is on the front
if any of its points is. Times are this machine's: the front is the machine's, and a report
says which machine it ran on.
"""

from __future__ import annotations


def front(points: dict) -> dict:
    """``points``: label → [(frame_s, relmse), …]; returns label → the indices of its points
    on the front (empty for a method off it).

    >>> front({"fast": [(0.1, 0.5)], "good": [(1.0, 0.01)], "worse": [(1.0, 0.6)]})
    {'fast': [0], 'good': [0], 'worse': []}
    """
    flat = [
        (t, e, label, i)
        for label, pts in points.items()
        for i, (t, e) in enumerate(pts)
        if t is not None and e is not None
    ]
    out: dict = {label: [] for label in points}
    for t, e, label, i in flat:
        dominated = any(t2 <= t and e2 <= e and (t2 < t or e2 < e) for t2, e2, _, _ in flat)
        if not dominated:
            out[label].append(i)
    return out


def curves(entries: dict) -> dict:
    """label → [(frame_s, relmse), …] of a models-table scene (``entries``: label → scores):
    each entry's curve where it has one, else its one point; unmeasured entries left out."""
    out = {}
    for label, e in entries.items():
        if "relmse" not in e:
            continue
        pts = [(p["frame_s"], p["relmse"]) for p in e.get("curve", ())]
        out[label] = pts or [(e["frame_s"], e["relmse"])]
    return out
