"""One publish per command: a command's files are written under temporary
names and renamed into place together, once every one of them has been
written; the outputs an earlier command wrote that the new ones make stale are
removed, and a manifest says which files belong to a complete publish.

The manifest (``manifest.json`` in the output directory) lists every published
file with its size and the command that wrote it. A publish first removes from
it the entries it is about to replace or remove (``"complete": false``, those
names kept under ``"unlisted"``), renames its files, removes the stale ones
(only files the manifest lists: a user's own file of the same name stays),
and writes the new manifest last, holding a lock on the directory throughout. A command
killed in between leaves a manifest that does not list the half-replaced
files, so the readers (:func:`check_published`) refuse them with one line
instead of mixing two runs; a command killed before its publish leaves only
hidden temporaries, which the next command in that directory removes
(:func:`remove_leftovers`).
"""

from __future__ import annotations

import errno
import json
import logging
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Iterable

from .exceptions import InputError

__all__ = ["MANIFEST", "OutputSet", "prepare_output_dir", "remove_leftovers", "read_manifest", "check_published"]

log = logging.getLogger("ssrtruth")

#: The manifest's file name (in every output directory).
MANIFEST = "manifest.json"
_MANIFEST_FORMAT = "ssrtruth-manifest/1"
#: Temporaries: ``.<stem>.<pid>.<random>.tmp<suffix>`` (the pid tells whether the writer still runs;
#: the random part is mkstemp's: eight of [a-z0-9_]).
_TEMPORARY = re.compile(r"^\.(?P<stem>.+)\.(?P<pid>\d{1,10})\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?$")
#: Temporaries of versions before the pid was in the name (``.<stem>.<random>.tmp.<ext>``: every
#: output had an extension).
_LEGACY_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp\.[A-Za-z0-9]+$")
#: A legacy temporary untouched this long (seconds) has no live writer.
_LEGACY_AGE = 3600.0
#: Test hook: called with the number of files renamed so far during a publish
#: (the kill tests stop the process there); None in normal use.
_after_rename = None


def prepare_output_dir(path: str | os.PathLike, *, name: str = "output", create: bool = True) -> Path:
    """Check the output directory (refusing an empty path and a path that is a
    file), remove the temporaries that killed commands left in it, and create
    it if asked.

    Errors name the parameter ``name`` (:meth:`InputError.for_parameter`).
    """
    if os.fspath(path) == "":
        raise InputError.for_parameter(name, "", "empty path (give a directory, e.g. -o out)")
    out = Path(path)

    def refuse(problem: str) -> InputError:
        return InputError.for_parameter(name, out, problem)  # a Path: shown unquoted

    if out.exists() and not out.is_dir():
        raise refuse("exists and is not a directory")
    parent = next((p for p in [out, *out.parents] if p.exists()), Path("."))
    if not parent.is_dir():
        raise refuse(f"{parent} is not a directory")
    if out.is_dir():
        read_manifest(out)  # a foreign or broken manifest.json: refused now, not after the work
        remove_leftovers(out)
    if not create:
        if not os.access(parent, os.W_OK):
            raise refuse(f"{parent} is not writable")
        return out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise refuse(f"cannot create directory ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise refuse("directory is not writable")
    return out


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except (OverflowError, ValueError):  # not a pid this system can have
        return False
    return True


def remove_leftovers(directory: str | os.PathLike) -> list[Path]:
    """Remove the hidden temporaries (``.*.tmp*``) that killed commands left in ``directory``.

    A temporary whose writing process no longer runs is removed; one of a live
    process (a command running beside this one) is kept. Temporaries of earlier
    versions, which carry no process id, are removed once an hour old.

    Returns
    -------
    list of Path
        The files removed.
    """
    removed, freed = [], 0
    now = time.time()
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(".") or not entry.is_file(follow_symlinks=False):
            continue
        match = _TEMPORARY.match(entry.name)
        if match:
            stale = not _process_alive(int(match["pid"]))
        elif _LEGACY_TEMPORARY.match(entry.name):
            try:
                stale = now - entry.stat(follow_symlinks=False).st_mtime > _LEGACY_AGE
            except OSError:
                continue
        else:
            continue
        if stale:
            try:
                freed += entry.stat(follow_symlinks=False).st_size
                os.unlink(entry.path)
                removed.append(Path(entry.path))
            except OSError:
                pass
    if removed:
        log.info(f"removed {len(removed)} temporary file(s) ({freed / 1e6:.1f} MB) that an interrupted command "
                 f"left in {directory}")
    return removed


def read_manifest(directory: str | os.PathLike) -> dict | None:
    """The manifest of ``directory`` (None where there is none: a directory written
    before manifests, or by hand).

    Raises
    ------
    InputError
        If the manifest cannot be read or is not one.
    """
    path = Path(directory) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: bad JSON, bad UTF-8, huge integers
        raise InputError(f"{path}: not a readable ssrtruth manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != _MANIFEST_FORMAT or not isinstance(data.get("files"),
                                                                                              dict):
        raise InputError(f"{path}: not an ssrtruth manifest (expected format {_MANIFEST_FORMAT!r})")
    return data


def check_published(directory: str | os.PathLike, names: Iterable[str], *, interrupted_only: bool = False) -> None:
    """Refuse to read a file of ``directory`` that is not part of a complete publish.

    Where the directory has a manifest, each of ``names`` that exists must be
    listed in it with its size; a directory without one (written before
    manifests existed) is accepted as it is. With ``interrupted_only``, only
    the files an interrupted publish left unlisted are refused (readers call
    that before reading the headers, and the full check after the headers'
    own checks, which say more about files that disagree).

    Raises
    ------
    InputError
        Naming the file and what to do.
    """
    manifest = read_manifest(directory)
    if manifest is None or (interrupted_only and not manifest.get("publishing")):
        return
    files = manifest["files"]
    for name in names:
        path = Path(directory) / name
        if not path.is_file():
            continue
        entry = files.get(name)
        if not isinstance(entry, dict) or entry.get("bytes") != path.stat().st_size:
            interrupted = manifest.get("publishing")
            why = (f"an earlier `{interrupted}` was interrupted while publishing" if interrupted
                   else "it changed after it was published")
            raise InputError(f"{path}: not part of a complete set of outputs ({why}); run the command again")


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def _write_manifest(directory: Path, files: dict, *, publishing: str | None, unlisted=()) -> None:
    """``publishing``: the command whose publish is under way (or was interrupted); ``unlisted``: the
    files it took off the list (being replaced or removed), so that a later publish knows them."""
    data = {"format": _MANIFEST_FORMAT, "complete": publishing is None, "files": dict(sorted(files.items()))}
    if publishing is not None:
        data["publishing"] = publishing
        data["unlisted"] = sorted(unlisted)
    fd, tmp = tempfile.mkstemp(prefix=f".manifest.{os.getpid()}.", suffix=".tmp.json", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(data, handle, indent=1)
            handle.write("\n")
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, directory / MANIFEST)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class OutputSet:
    """Collect the files of one command; publish them together.

    >>> with OutputSet(directory, command="render") as out:     # doctest: +SKIP
    ...     write_exr(out.path("gbuffer.exr"), ...)
    ...     image.save(out.path("color.png"))

    Inside the block :meth:`path` hands out hidden temporary names in the same
    directory (so each final rename is atomic). On success they are renamed to
    their final names, the files of ``stale`` that this command did not write
    are removed (outputs of an earlier command that the new ones invalidate,
    e.g. a report after a new render), and the manifest is updated (see the
    module's docstring). On any exception the temporaries are removed and no
    final file is touched. An ``OSError`` while writing (a full disk:
    ``ENOSPC``) is raised again naming the final file (``filename``) instead
    of its temporary.

    Parameters
    ----------
    directory : path
        An existing directory.
    command : str
        What publishes (``"render"``, ``"run"`` ...), recorded in the manifest.
    stale : iterable of str
        File names (in ``directory``) that this publish makes stale.
    manifest : bool
        Keep the directory's ``manifest.json`` (outputs of commands); off for
        a lone file replaced in a folder of other things (a reference file).
    """

    def __init__(self, directory: str | os.PathLike, *, command: str = "write", stale: Iterable[str] = (),
                 manifest: bool = True):
        self.directory = Path(directory)
        self.command = command
        self.manifest = manifest
        self.stale = list(stale)
        self._pending: list[tuple[Path, Path]] = []
        self.planned: list[Path] = []
        self.written: list[Path] = []
        self.replaced: list[Path] = []
        self.removed: list[Path] = []

    def path(self, name: str) -> Path:
        """A temporary path that becomes ``directory / name`` when the set is published."""
        final = self.directory / name
        if final.name == MANIFEST:
            raise ValueError(f"{MANIFEST} is written by the publish itself")
        fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}.{os.getpid()}.", suffix=f".tmp{final.suffix}",
                                   dir=self.directory)
        os.close(fd)
        self._pending.append((Path(tmp), final))
        self.planned.append(final)
        return Path(tmp)

    def __enter__(self) -> "OutputSet":
        return self

    def _final_name(self, exc: OSError) -> Path | None:
        """The output an OSError was about: its temporary's final name, else the file being written (the last)."""
        if exc.filename is not None:
            for tmp, final in self._pending:
                if os.fspath(exc.filename) == os.fspath(tmp):
                    return final
        return self._pending[-1][1] if self._pending else None

    def _about_writing(self, exc: OSError) -> bool:
        """Whether an OSError inside the block was about writing the outputs (not, say, reading an input)."""
        pending = {os.fspath(tmp) for tmp, _ in self._pending}
        if exc.filename is not None:
            return os.fspath(exc.filename) in pending
        return exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO)

    def _publish(self) -> None:
        blocked = [final for _, final in self._pending if final.exists() and not final.is_file()]
        if blocked:
            raise InputError(f"{blocked[0]}: exists and is not a file; nothing was written")
        if not self.manifest:
            self._rename()
            return
        import fcntl

        # The directory itself is the lock (flock on its descriptor): no lock file to leave behind.
        lock = os.open(self.directory, os.O_RDONLY)
        try:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX)
            except OSError as exc:  # a file system without flock (some network mounts): publish unlocked
                log.debug(f"{self.directory}: no lock for the publish ({exc.strerror})")
            self._publish_listed()
        finally:
            os.close(lock)  # releases the lock

    def _publish_listed(self) -> None:
        new = {final.name for _, final in self._pending}
        manifest = read_manifest(self.directory)
        if manifest is None:
            # Written before manifests: what is there is accepted as it is (check_published), so list it;
            # a stale name goes only where an earlier ssrtruth render was.
            ours = (self.directory / "gbuffer.exr").is_file()
            earlier = "an earlier version" if ours else "unknown"  # "unknown": never removed as stale
            files = {p.name: {"bytes": p.stat().st_size, "written_by": earlier} for p in self.directory.iterdir()
                     if p.is_file() and not p.name.startswith(".")}
        else:
            files, ours = manifest["files"], False
        # Files an interrupted publish took off the list (being replaced or removed): still ssrtruth's.
        pending = set(manifest.get("unlisted", ())) if manifest else set()
        interrupted = manifest.get("publishing") if manifest and pending else None
        published = {name for name, entry in files.items() if entry.get("written_by") != "unknown"} | pending
        # Only what ssrtruth published is removed: a user's own report.html in the folder stays.
        stale = [self.directory / name for name in dict.fromkeys(self.stale)
                 if name not in new and (self.directory / name).is_file() and (name in published or ours)]
        kept = {name: entry for name, entry in files.items()
                if name not in new and (self.directory / name) not in stale}
        unlisted = pending | {name for name in new if (self.directory / name).exists()} | {p.name for p in stale}
        # Nothing half-replaced stays listed while the files move.
        _write_manifest(self.directory, kept, publishing=self.command, unlisted=unlisted)
        self._rename()
        for path in stale:
            path.unlink(missing_ok=True)
            self.removed.append(path)
        if self.removed:
            names = ", ".join(p.name for p in self.removed[:4]) + (" ..." if len(self.removed) > 4 else "")
            log.info(f"removed {len(self.removed)} earlier output(s) that no longer match the new ones: {names}")
        for final in self.written:
            kept[final.name] = {"bytes": final.stat().st_size, "written_by": self.command}
        # What an earlier interrupted publish left unlisted and this one neither rewrote nor removed.
        remaining = {name for name in pending - new - {p.name for p in stale} if (self.directory / name).exists()}
        _write_manifest(self.directory, kept, publishing=interrupted if remaining else None, unlisted=remaining)

    def _rename(self) -> None:
        mode = 0o666 & ~_umask()  # mkstemp makes 0600 files; outputs get the usual permissions
        for tmp, final in self._pending:
            if final.exists():
                self.replaced.append(final)
            os.chmod(tmp, mode)
            os.replace(tmp, final)
            self.written.append(final)
            if _after_rename is not None:
                _after_rename(len(self.written))

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, OSError) and not self.written and self._about_writing(exc):
            # Disk full, quota, I/O error while writing: one line naming the output, not its temporary.
            final = self._final_name(exc)
            for tmp, _ in self._pending:
                tmp.unlink(missing_ok=True)
            self._pending.clear()
            problem = exc.strerror or str(exc) or type(exc).__name__
            raise OSError(exc.errno, f"{problem} while writing it; nothing was written",
                          os.fspath(final) if final is not None else os.fspath(self.directory)) from None
        try:
            if exc_type is None:
                self._publish()
        except OSError as exc:
            done = ", ".join(p.name for p in self.written) or "none"
            raise InputError(f"{self.directory}: publishing the outputs failed ({exc.strerror}); "
                             f"already replaced: {done}") from None
        finally:
            for tmp, _ in self._pending:
                tmp.unlink(missing_ok=True)
            self._pending.clear()
        return False
