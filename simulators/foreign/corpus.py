"""A case's log on disk: rendered and written once, then reused from a cache folder keyed by the
generator's VERSION (bump it whenever a scene, condition, motion or case changes its frames)."""
from __future__ import annotations

import os
from pathlib import Path

from simulators.foreign.cases import Case
from simulators.foreign.conditions import render
from simulators.foreign.writers import WRITERS

VERSION = 1


def cache_folder(root: Path) -> Path:
    return Path(root) / f"foreign-v{VERSION}"


def log_for(case: Case, root: Path, folder: Path | None = None) -> Path:
    """The .mcap of the case under root's versioned cache (or `folder`: the held-out cases' own),
    written now if it is not there."""
    folder = Path(folder) if folder is not None else cache_folder(root)
    folder.mkdir(parents=True, exist_ok=True)
    done = folder / f"{case.name}.done"  # names the log, written last: a log cut short is redone
    if done.exists():
        return folder / done.read_text().strip()
    frames = render(case.layer(case.size, case.reach), case.motion, case.conditions, case.size, case.times)
    # a name of this process's own: a test and a benchmark writing the same case never share a file
    path = WRITERS[case.writer](folder / f"{case.name}-{os.getpid()}.mcap", frames, case.times)
    tmp = done.with_suffix(".tmp")
    tmp.write_text(str(path.relative_to(folder)))
    os.replace(tmp, done)
    return path
