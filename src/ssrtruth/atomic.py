"""One publish per command: a command's files are written under temporary
names and renamed into place together, once every one of them has been
written; the outputs an earlier command wrote that the new ones make stale are
removed, and a manifest says which files belong to a complete publish.

The manifest (``manifest.json`` in the output directory) lists every published
file with its size and the command that wrote it. A publish first removes from
it the entries it is about to replace (``"complete": false``), renames its
files, removes the stale ones, and writes the new manifest last. A command
killed in between leaves a manifest that does not list the half-replaced
files, so the readers (:func:`check_published`) refuse them with one line
instead of mixing two runs; a command killed before its publish leaves only
hidden temporaries, which the next command in that directory removes
(:func:`remove_leftovers`).
"""

from __future__ import annotations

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
#: Temporaries: ``.<stem>.<pid>.<random>.tmp<suffix>`` (the pid tells whether the writer still runs).
_TEMPORARY = re.compile(r"^\.(?P<stem>.+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp(\.[A-Za-z0-9]+)?$")
#: Temporaries of versions before the pid was in the name (``.<stem>.<random>.tmp<suffix>``).
_LEGACY_TEMPORARY = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?$")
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
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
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


def _write_manifest(directory: Path, files: dict, *, publishing: str | None) -> None:
    data = {"format": _MANIFEST_FORMAT, "complete": publishing is None, "files": dict(sorted(files.items()))}
    if publishing is not None:
        data["publishing"] = publishing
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

    def _publish(self) -> None:
        blocked = [final for _, final in self._pending if final.exists() and not final.is_file()]
        if blocked:
            raise InputError(f"{blocked[0]}: exists and is not a file; nothing was written")
        new = {final.name for _, final in self._pending}
        stale = [self.directory / name for name in dict.fromkeys(self.stale) if name not in new]
        stale = [path for path in stale if path.is_file()]
        manifest = (read_manifest(self.directory) if self.manifest else None) or {"files": {}}
        kept = {name: entry for name, entry in manifest["files"].items()
                if name not in new and (self.directory / name) not in stale}
        if self.manifest:
            _write_manifest(self.directory, kept, publishing=self.command)  # nothing half-replaced stays listed
        mode = 0o666 & ~_umask()  # mkstemp makes 0600 files; outputs get the usual permissions
        for tmp, final in self._pending:
            if final.exists():
                self.replaced.append(final)
            os.chmod(tmp, mode)
            os.replace(tmp, final)
            self.written.append(final)
            if _after_rename is not None:
                _after_rename(len(self.written))
        for path in stale:
            path.unlink(missing_ok=True)
            self.removed.append(path)
        if self.removed:
            names = ", ".join(p.name for p in self.removed[:4]) + (" ..." if len(self.removed) > 4 else "")
            log.info(f"removed {len(self.removed)} earlier output(s) that no longer match the new ones: {names}")
        if self.manifest:
            for final in self.written:
                kept[final.name] = {"bytes": final.stat().st_size, "written_by": self.command}
            _write_manifest(self.directory, kept, publishing=None)

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, OSError) and not self.written:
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
