"""Weldscope algorithms, file formats, serial protocol and simulation.

Nothing in this package imports Qt: the CLI, GUI workers, tests and benchmarks all call it.
Units: millimetres and radians; pixel quantities carry a ``_px`` suffix.
"""
