"""Every command's output files, checked before any work: one set of rules for -o/--out, --plot,
--csv across run, calibrate, analyze, sweep, compare and report.

An output is refused (exit 2, nothing moved, nothing written) when it is an input of the same
command (the log, the protocol, the calibration: by resolved path and by inode, so symlinks and
hard links count), another output of the same command, a folder or special file, in a folder
that does not exist or cannot be written, a symbolic link (never written through), of a format
the writer cannot make, or an existing file without --overwrite. Writing itself is rig.core.files: a run's log exclusively under its
final name, every other output to a temp name renamed on success.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from rig.cli.common import BadInput
from rig.core.files import same_file

STDOUT = "-"
PLOT_FORMATS = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Output:
    """One file a command will write: the flag that named it, the path, what it may be."""

    flag: str
    path: str | Path | None
    suffixes: tuple[str, ...] = ()  # allowed suffixes (lower case); empty: any
    stdout_ok: bool = False  # "-" means stdout
    make_folder: bool = False  # a missing folder is made (a run's log), not refused


def add_overwrite_option(parser) -> None:
    parser.add_argument("--overwrite", action="store_true", help="replace output files that exist (never an input)")


def check_outputs(outputs: list[Output], inputs: list[tuple[str, str | Path]], overwrite: bool) -> None:
    """BadInput naming the first output that must not be written (see module docstring)."""
    planned: list[tuple[str, Path]] = []
    for out in outputs:
        if out.path is None or (out.stdout_ok and str(out.path) == STDOUT):
            continue
        path = Path(out.path)
        where = f"{out.flag} {path}"
        if str(out.path) == STDOUT:
            raise BadInput(f"{where}: '-' (stdout) is not an output here")
        for label, given in inputs:
            if same_file(path, Path(given)):
                raise BadInput(f"{where}: that is the {label} itself ({given}); give another file")
        for flag, other in planned:
            if same_file(path, other):
                raise BadInput(f"{where}: the same file as {flag} {other}; give each output its own file")
        if out.suffixes and path.suffix.lower() not in out.suffixes:
            first, others = out.suffixes[0], ", ".join(out.suffixes[1:])
            article = "an" if first[1] in "aefhilmnorsx" else "a"
            raise BadInput(f"{where}: expected {article} {first} file" + (f" (or {others})" if others else ""))
        _check_place(path, where, overwrite, out.make_folder)
        planned.append((out.flag, path))


def _check_place(path: Path, where: str, overwrite: bool, make_folder: bool = False) -> None:
    folder = path.parent
    if make_folder and not folder.exists():
        return
    if not folder.is_dir():
        raise BadInput(f"{where}: no such folder {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BadInput(f"{where}: cannot write in folder {folder}")
    if path.is_symlink():
        raise BadInput(f"{where}: a symbolic link; an output is never written through one")
    if path.is_dir():
        raise BadInput(f"{where}: is a folder")
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise BadInput(f"{where}: not a regular file; refusing to replace it")
        if not overwrite:
            raise BadInput(f"{where}: exists; give --overwrite to replace it, or another name")
