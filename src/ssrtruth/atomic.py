"""All-or-nothing output: files are written under temporary names and renamed
into place only when every one of them has been written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .exceptions import InputError

__all__ = ["OutputSet", "prepare_output_dir"]


def prepare_output_dir(path: str | os.PathLike, *, name: str = "output", create: bool = True) -> Path:
    """Check the output directory (refusing a path that is a file); create it if asked.

    Errors name the parameter ``name`` (:meth:`InputError.for_parameter`).
    """
    out = Path(path)

    def refuse(problem: str) -> InputError:
        return InputError.for_parameter(name, out, problem)  # a Path: shown unquoted

    if out.exists() and not out.is_dir():
        raise refuse("exists and is not a directory")
    parent = next((p for p in [out, *out.parents] if p.exists()), Path("."))
    if not parent.is_dir():
        raise refuse(f"{parent} is not a directory")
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


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


class OutputSet:
    """Collect the files of one command; publish them together.

    >>> with OutputSet(directory) as out:          # doctest: +SKIP
    ...     write_exr(out.path("gbuffer.exr"), ...)
    ...     image.save(out.path("color.png"))

    Inside the block :meth:`path` hands out hidden temporary names in the same
    directory (so the final rename is atomic). On success they are renamed to
    their final names; on any exception they are removed and no final file is
    touched. An ``OSError`` while writing (a full disk: ``ENOSPC``) is raised
    again naming the final file (``filename``) instead of its temporary, with
    every temporary removed.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)
        self._pending: list[tuple[Path, Path]] = []
        self.written: list[Path] = []
        self.replaced: list[Path] = []

    def path(self, name: str) -> Path:
        final = self.directory / name
        fd, tmp = tempfile.mkstemp(prefix=f".{final.stem}.", suffix=f".tmp{final.suffix}",
                                   dir=self.directory)
        os.close(fd)
        self._pending.append((Path(tmp), final))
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
                blocked = [final for _, final in self._pending if final.exists() and not final.is_file()]
                if blocked:
                    raise InputError(f"{blocked[0]}: exists and is not a file; nothing was written")
                mode = 0o666 & ~_umask()  # mkstemp makes 0600 files; outputs get the usual permissions
                for tmp, final in self._pending:
                    if final.exists():
                        self.replaced.append(final)
                    os.chmod(tmp, mode)
                    os.replace(tmp, final)
                    self.written.append(final)
        except OSError as exc:
            done = ", ".join(p.name for p in self.written) or "none"
            raise InputError(f"{self.directory}: publishing the outputs failed ({exc.strerror}); "
                             f"already replaced: {done}") from None
        finally:
            for tmp, _ in self._pending:
                tmp.unlink(missing_ok=True)
            self._pending.clear()
        return False
