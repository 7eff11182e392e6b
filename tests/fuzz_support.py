"""Shared pieces of the property-based fuzz tests (tests/test_fuzz_*.py).

The contract every fuzz case checks (README, "Command line"; cli.py): a case
ends in success, or in exactly one line ``ssrtruth: error: ...`` on stderr
with exit status 2 -- no traceback, no hang (a per-case timeout), and nothing
half-written (after a failure the output directory is as it was, and it
never holds temporaries ``.*.tmp*``).

Hypothesis profiles
-------------------
``ci`` (the default)
    Derandomized (the same cases on every run), no example database, no
    deadline: about 580 cases over the three files' default tests, ~13 s on
    the project's 2-core machine (``make test`` runs them).
``thorough``
    The same tests with 10-40x the cases, still derandomized:
    ``SSRTRUTH_FUZZ=thorough pytest -m "not slow" tests/test_fuzz_*.py``.
    The ``slow``-marked ``*_thorough`` tests use it unconditionally, 15,930
    cases in all: ``pytest -m slow tests/test_fuzz_*.py`` (see the final
    report of issue 12, item 9 for its time; a few minutes on 2 cores).

Environment switches for a bug hunt (with ``-s``):
``SSRTRUTH_FUZZ_COLLECT=FILE`` appends every unexpected exception (its last
traceback line, where, and the case) to FILE instead of failing, so one run
surveys every distinct bug; ``SSRTRUTH_FUZZ_VERBOSE=1`` prints each CLI case
and its last stderr line.

Valid but expensive values (huge films, cubemaps, sample counts) are left out
of the strategies on purpose: a legitimate slow request is not a hang.

Known bugs
----------
A failure the fuzzers have found is listed in :data:`KNOWN_BUGS` with a
pattern of its traceback's last line; the fuzz tests then count it instead
of failing (so that they keep looking for new ones), and each has a minimal
reproducer marked ``xfail(strict=True)`` in its test file: when the library
fixes the bug the reproducer XPASSes, the strict xfail fails, and the entry
here is to be removed.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import traceback
from pathlib import Path

from hypothesis import HealthCheck, settings

#: Per-case wall-clock limit (seconds) for in-process cases.
CASE_TIMEOUT = 20.0

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                           HealthCheck.data_too_large, HealthCheck.filter_too_much])
settings.register_profile(
    "thorough", parent=settings.get_profile("ci"))

PROFILE = os.environ.get("SSRTRUTH_FUZZ", "ci")
if PROFILE not in ("ci", "thorough"):
    raise ValueError(f"SSRTRUTH_FUZZ={PROFILE!r}: expected 'ci' or 'thorough'")


def fuzz_settings(ci: int, thorough: int, *, profile: str | None = None) -> settings:
    """Hypothesis settings with ``ci`` or ``thorough`` examples, per ``profile``
    (default: the ``SSRTRUTH_FUZZ`` environment variable, ``ci`` when unset)."""
    profile = profile or PROFILE
    return settings(settings.get_profile(profile), max_examples=ci if profile == "ci" else thorough)


class CaseTimeout(BaseException):
    """A fuzz case ran past :data:`CASE_TIMEOUT` (a BaseException, so that no
    ``except Exception`` in the library swallows it)."""


@contextlib.contextmanager
def time_limit(seconds: float = CASE_TIMEOUT):
    """Raise :class:`CaseTimeout` in the main thread after ``seconds`` (SIGALRM)."""
    def expire(signum, frame):
        raise CaseTimeout(f"case ran longer than {seconds} s (a hang?)")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


#: name -> (exception type names, regex on the traceback's last line, the
#: function of the deepest library frame). Each has a strict-xfail reproducer
#: in the test file named in its comment.
#: Empty: every bug found so far is fixed (their reproducers are the
#: ``test_regression_*`` tests of the fuzz files). An entry looks like
#: ``"cli-choice-flag-given-double-dash": (("TypeError",), r"unhashable type: 'list'", "_check")``.
KNOWN_BUGS: dict[str, tuple[tuple[str, ...], str, str]] = {}


def _library_function(exc: BaseException) -> str:
    """The function of the deepest traceback frame inside the library (not tests, not site-packages)."""
    name = "?"
    for frame in traceback.extract_tb(exc.__traceback__):
        path = frame.filename.replace(os.sep, "/")
        if "/tests/" not in path and "site-packages" not in path and ("/ssrtruth/" in path or "/gt/" in path):
            name = frame.name
    return name


def known_bug(exc: BaseException) -> str | None:
    """The :data:`KNOWN_BUGS` name matching ``exc``, if any."""
    last = last_line(exc)
    function = _library_function(exc)
    for name, (kinds, pattern, where) in KNOWN_BUGS.items():
        if type(exc).__name__ in kinds and re.search(pattern, last) and function == where:
            return name
    return None


def last_line(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


#: ``SSRTRUTH_FUZZ_VERBOSE=1``: print every CLI case and its last stderr line (with ``-s``).
VERBOSE = bool(os.environ.get("SSRTRUTH_FUZZ_VERBOSE"))

#: ``SSRTRUTH_FUZZ_COLLECT=FILE``: instead of failing on an unexpected
#: exception, append its last traceback line and the case to FILE (a survey
#: of every distinct bug in one run; the test then passes).
COLLECT = os.environ.get("SSRTRUTH_FUZZ_COLLECT")


def _unexpected(exc: BaseException, what: str) -> str:
    name = known_bug(exc)
    if name is None and COLLECT:
        frames = traceback.extract_tb(exc.__traceback__)
        where = f"{Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else "?"
        with open(COLLECT, "a") as handle:
            handle.write(f"{last_line(exc)}\t{where} in {_library_function(exc)}\t{what}\n")
        name = "collected"
    if name is None:
        raise exc
    count(f"known bug {name}")
    return f"known: {name}"


#: Counters of what the fuzz cases ended in (printed with ``-s``; a sanity check
#: that the mutations reach both outcomes).
OUTCOMES: dict[str, int] = {}


def count(outcome: str) -> None:
    OUTCOMES[outcome] = OUTCOMES.get(outcome, 0) + 1


def listing(folder: Path) -> dict[str, tuple[int, int]]:
    """Relative path -> (size, mtime_ns) of every file under ``folder`` (empty if absent)."""
    folder = Path(folder)
    if not folder.exists():
        return {}
    out = {}
    for path in folder.rglob("*"):
        if path.is_file() or path.is_symlink():
            stat = path.lstat()
            out[str(path.relative_to(folder))] = (stat.st_size, stat.st_mtime_ns)
    return out


TEMPORARY = re.compile(r"(^|/)\..*\.tmp")


def temporaries(folder: Path) -> list[str]:
    return sorted(name for name in listing(folder) if TEMPORARY.search(name))


def check_cli_outcome(code: int, err: str, *, watched=(), before=None, what="") -> str:
    """Assert the CLI contract; returns ``"ok"`` or ``"error"``.

    ``watched``: folders that must hold no temporaries; ``before``: their
    listings before the call, which a failure must leave unchanged.
    """
    assert "Traceback" not in err, f"{what}: traceback on stderr:\n{err}"
    for folder in watched:
        assert not temporaries(folder), f"{what}: temporaries left in {folder}: {temporaries(folder)}"
    if code == 0:
        return "ok"
    assert code == 2, f"{what}: exit status {code}, stderr:\n{err}"
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("ssrtruth: error: ")]
    others = [line for line in lines if not line.startswith(("ssrtruth: error: ", "ssrtruth: warning: "))]
    assert len(errors) == 1 and not others, f"{what}: expected exactly one error line, got:\n{err}"
    assert errors[0] == lines[-1], f"{what}: the error line is not the last line:\n{err}"
    if before is not None:
        for folder, listed in zip(watched, before):
            assert listing(folder) == listed, f"{what}: a failed command changed {folder}"
    return "error"


def run_cli(capsys, argv, *, watched=(), what="", timeout: float = CASE_TIMEOUT) -> str:
    """``ssrtruth.cli.main(argv)`` in-process under a time limit; checks the
    contract and returns ``"ok"``, ``"error"`` or ``"known: NAME"``.

    An exception escaping ``main`` is the bug the contract forbids (Python would
    print its traceback): it is raised again unless it is a known bug.
    """
    from ssrtruth.cli import main

    watched = [Path(w) for w in watched]
    before = [listing(w) for w in watched]
    capsys.readouterr()
    try:
        with time_limit(timeout):
            code = main([str(a) for a in argv])
    except SystemExit as exc:  # main() returns codes; a SystemExit escaping it is a bug too
        raise AssertionError(f"{what}: SystemExit({exc.code}) escaped main()") from exc
    except CaseTimeout:
        raise
    except Exception as exc:
        capsys.readouterr()
        return _unexpected(exc, what)
    err = capsys.readouterr().err
    outcome = check_cli_outcome(code, err, watched=watched, before=before, what=what)
    count(outcome)
    if VERBOSE:
        with capsys.disabled():
            print(f"{outcome}: {what} -> {err.strip().splitlines()[-1] if err.strip() else ''}")
    return outcome


def call_library(function, *args, what="", **kwargs) -> str:
    """A library call that reads bad input: success, or an ``InputError`` (or the
    ``BackendError``/``OSError`` the CLI also turns into one line) whose message
    is one line; returns ``"ok"``, ``"error"`` or ``"known: NAME"``."""
    from ssrtruth.exceptions import BackendError, InputError

    import warnings

    try:
        with time_limit(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            function(*args, **kwargs)
        for warning in caught:  # what can go on is a warning, also of one line
            text = str(warning.message).strip()
            assert text and "\n" not in text, f"{what}: warning not one line: {text!r}"
    except (InputError, BackendError, OSError) as exc:
        message = str(exc)
        assert message.strip() and "\n" not in message.strip(), f"{what}: not one line: {message!r}"
        count("error")
        return "error"
    except CaseTimeout:
        raise
    except Exception as exc:
        return _unexpected(exc, what)
    count("ok")
    return "ok"


def report_outcomes(module_name: str):
    """A module fixture's body: print what the module's cases ended in (seen with ``-s``)."""
    OUTCOMES.clear()
    yield
    print(f"\n{module_name}: fuzz outcomes {dict(sorted(OUTCOMES.items()))}")
