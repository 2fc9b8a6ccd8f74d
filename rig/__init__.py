"""rig: run motion-estimation experiments on a stage and a camera, log them to MCAP, compare.

From Python (docs/python.md): `rig.open(path)` -> Run, `rig.analyze(...)`, `rig.compare(...)`,
`rig.run_protocol(...)`, `rig.runs(folder)`. They load on first use (module __getattr__), so
`import rig` stays as light as protocol scripts and `rig --help` need.
"""

from rig.core.version import VERSION as __version__

_LAZY = {
    "open": ("rig.api.run", "open_run"),
    "Run": ("rig.api.run", "Run"),
    "analyze": ("rig.api.analysis", "analyze"),
    "compare": ("rig.api.analysis", "compare"),
    "run_protocol": ("rig.run.experiment", "run_protocol"),
    "runs": ("rig.api.catalogue", "runs"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    """The Python API's names, imported when first asked for."""
    if name not in _LAZY:
        raise AttributeError(f"module 'rig' has no attribute {name!r}")
    import importlib

    module, attribute = _LAZY[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
