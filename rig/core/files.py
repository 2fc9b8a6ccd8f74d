"""Writing output files without losing anything: exclusive creation, temp-then-rename, same-file checks.

Two ways to write, by what a crash should leave behind:
- a run's MCAP log is created exclusively under its final name (`LogFile`) and written in place,
  so a crashed run leaves a readable, recoverable log; a second run aiming at the same name is
  refused, and a file being written is locked so `--overwrite` cannot pull it away from its run;
- everything derived (plots, CSV, reports, calibrations, re-analysed logs) is written to a temp
  name beside it and renamed onto the final name on success (`replacing`), so a failure leaves
  the old file, or none, never half a file.
"""
from __future__ import annotations

import contextlib
import os
import re
import secrets
from pathlib import Path
from typing import Iterator

from ground.errors import BadInput

try:
    import fcntl
except ImportError:  # not POSIX: no advisory locks, exclusive creation still holds
    fcntl = None  # type: ignore[assignment]


class OutputError(BadInput):
    """An output that must not be written: it exists, is an input, or cannot be made (bad input)."""


def safe_name(name: str) -> str:
    """A name as one harmless file-name part (no folders, no leading dots, bounded length)."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._")[:100].strip("._")
    return cleaned or "run"


def relative_names(paths: list[Path]) -> dict[Path, str]:
    """Each path named relative to the folder all of them share ('/'-separated): a folder's logs
    by their place in it, so two logs of one file name in different subfolders stay apart."""
    if not paths:
        return {}
    absolute = [p.absolute() for p in paths]
    common = Path(os.path.commonpath([p.parent for p in absolute]))
    return {p: a.relative_to(common).as_posix() for p, a in zip(paths, absolute)}


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file: by resolved path (through symlinks, also for files not
    made yet) or, when both exist, by device and inode (hard links, bind mounts)."""
    try:
        if Path(a).resolve() == Path(b).resolve():
            return True
    except (OSError, RuntimeError):  # a symlink loop: compare what exists
        pass
    try:
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _temp_beside(path: Path) -> Path:
    """A fresh hidden name in path's folder, keeping its suffix (matplotlib picks formats by it)."""
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}.part{path.suffix}")


@contextlib.contextmanager
def replacing(path: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temp path to write; on success it becomes `path` (replacing an old file only with
    overwrite, else OutputError if one appeared meanwhile); on failure it is removed."""
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield tmp
        if not tmp.exists():  # the writer wrote nothing (e.g. failed quietly): nothing to publish
            raise OutputError(f"{path}: nothing was written")
        if overwrite:
            os.replace(tmp, path)
        else:
            _publish_exclusive(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _publish_exclusive(tmp: Path, path: Path) -> None:
    """Rename tmp to path unless path exists (a hard link fails if it does: no race)."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise OutputError(f"{path}: exists (written meanwhile by something else); nothing replaced") from None
    except OSError:  # a file system without hard links: check, then rename
        if path.exists():
            raise OutputError(f"{path}: exists (written meanwhile by something else); nothing replaced") from None
        os.replace(tmp, path)


class LogFile:
    """A run's log file, claimed before anything moves: created exclusively (a second run aiming at
    it is refused) and locked while the run writes it. With overwrite an existing log is replaced
    only when recording begins (`begin()`), so a run refused by its checks leaves it intact."""

    def __init__(self, path: str | Path, overwrite: bool = False) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._pending_replace = False
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise OutputError(f"{self.path}: exists; give --overwrite (from Python: overwrite=True) to replace "
                                  "it, or another name")
            if not self.path.is_file():
                raise OutputError(f"{self.path}: not a regular file; refusing to replace it")
            if _locked(self.path):
                raise OutputError(f"{self.path}: being written by another run")
            self._pending_replace = True
        else:
            self._create()

    @classmethod
    def fresh(cls, folder: str | Path, name: str, stamp: str, siblings: tuple[str, ...] = (".png",)) -> "LogFile":
        """folder/<name>_<stamp>.mcap, never an existing file nor one whose sibling (the plot beside
        it) exists: the next free -2, -3, ... is taken, also against a concurrent run."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        stem = f"{safe_name(name)}_{stamp}"
        for n in range(1, 10000):
            path = folder / (f"{stem}.mcap" if n == 1 else f"{stem}-{n}.mcap")
            if any(path.with_suffix(s).exists() for s in siblings):
                continue
            try:
                return cls(path)
            except OutputError:
                continue
        raise OutputError(f"{folder}: no free log name for {stem}")

    def _create(self) -> None:
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise OutputError(f"{self.path}: exists (another run is writing it?); give another name") from None
        except FileNotFoundError:
            raise OutputError(f"{self.path}: no such folder {self.path.parent}") from None
        except IsADirectoryError:
            raise OutputError(f"{self.path}: is a folder") from None
        if fcntl is not None:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)

    def begin(self) -> Path:
        """Recording starts now: an old log asked to be overwritten goes, this run's file is made."""
        if self._pending_replace:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self._pending_replace = False
            self._create()
        return self.path

    def abandon(self) -> None:
        """Release the claim; if nothing was recorded (refused before the start) the empty file goes.
        Safe after a run: a log that began is never empty."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                mine, there = os.fstat(self._fd), os.stat(self.path)
                if mine.st_size == 0 and (mine.st_dev, mine.st_ino) == (there.st_dev, there.st_ino):
                    self.path.unlink()
        self.release()

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None


def _locked(path: Path) -> bool:
    """Whether another process holds the run lock on this file."""
    if fcntl is None:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)
