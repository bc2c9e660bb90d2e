"""Errors a technician reads.

Every error raised for bad input (a file, a board size, a pose set, a port) is a
``WeldscopeError`` whose message says what is wrong and what to do. The CLI prints the message
to stderr and exits non-zero; the GUI shows it in a dialog or status line.
"""
from __future__ import annotations


class WeldscopeError(Exception):
    """An expected failure with a message meant for the technician."""

    exit_code: int = 1


class InputError(WeldscopeError):
    """Bad or missing input: unreadable file, wrong size, empty folder."""

    exit_code = 2


class CalibrationError(WeldscopeError):
    """A calibration cannot be computed or trusted (too few views, degenerate poses)."""

    exit_code = 2


class CompatibilityError(WeldscopeError):
    """A stored file does not fit the data it is used with (image size, camera id, rig)."""

    exit_code = 2
