"""Depth-free baselines (SPEC §7): what the thesis' study compared against.

One module per effect (``fog``, ``bokeh``, ``star``), each a small registry of named
baselines. They need no depth: they stand for the Photoshop-tutorial versions.
"""
