"""Errors that the CLI reports as one line with exit status 2."""

from __future__ import annotations

__all__ = ["InputError", "BackendError"]


class InputError(ValueError):
    """A user-supplied input is invalid.

    The message names the input and the problem in one line, e.g.
    ``"--size 0x720: width and height must be between 1 and 8192"``.
    """


class BackendError(RuntimeError):
    """The compute backend (Dr.Jit / Mitsuba) cannot run on this machine."""
