"""Errors that the CLI reports as one line with exit status 2."""

from __future__ import annotations

__all__ = ["InputError", "BackendError"]


def _shown(value) -> str:
    """A value as an error message shows it: strings quoted, numbers plain."""
    return repr(value) if isinstance(value, str) else str(value)


class InputError(ValueError):
    """A user-supplied input is invalid.

    The message names the input and the problem in one line. Library code
    names the *parameter* (``"max_steps 0: must be an integer between 1 and
    1048576"``) through :meth:`for_parameter`; the CLI renames it to its flag
    with :meth:`named` (``"--max-steps 0: ..."``), so library messages never
    mention command-line flags.

    Attributes
    ----------
    parameter : str or None
        The parameter's name in the Python API (``"max_steps"``), when the
        error is about one parameter's value.
    value : object
        The rejected value (with ``parameter``).
    problem : str or None
        What is wrong with it (with ``parameter``).
    """

    def __init__(self, message: str, *, parameter: str | None = None, value=None, problem: str | None = None):
        super().__init__(message)
        self.parameter = parameter
        self.value = value
        self.problem = problem

    @classmethod
    def for_parameter(cls, parameter: str, value, problem: str) -> "InputError":
        """``"<parameter> <value>: <problem>"``, with the parts kept for :meth:`named`."""
        error = cls("", parameter=parameter, value=value, problem=problem)
        error.args = (error.named(parameter),)
        return error

    def named(self, name: str) -> str:
        """The message with the parameter called ``name`` (e.g. its CLI flag); unchanged without a parameter."""
        if self.parameter is None:
            return str(self)
        value = "" if self.value in (None, "") else f" {_shown(self.value)}"
        return f"{name}{value}: {self.problem}"


class BackendError(RuntimeError):
    """The compute backend (Dr.Jit / Mitsuba) cannot run on this machine."""
