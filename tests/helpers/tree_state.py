"""What attack tests compare before and after: every entry under a folder with its content hash,
so "nothing written outside the output path" and "inputs intact" are one equality."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path


def tree(folder: Path) -> dict[str, str]:
    """Relative path -> sha256 of a file, `link -> TARGET` of a symlink, `dir` of a folder."""
    out: dict[str, str] = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            path = Path(root) / name
            key = str(path.relative_to(folder))
            if path.is_symlink():
                out[key] = f"link -> {os.readlink(path)}"
            elif path.is_dir():
                out[key] = "dir"
            else:
                out[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def without(state: dict[str, str], inside: str) -> dict[str, str]:
    """The state with everything under `inside` (the output path) left out."""
    return {k: v for k, v in state.items() if k != inside and not k.startswith(inside + os.sep)}
