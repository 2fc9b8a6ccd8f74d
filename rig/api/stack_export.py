"""A run's frames as an OME-TIFF stack, so Fiji and napari open it with the right time and scale:
one plane per logged frame with its `DeltaT` (s from the first frame), and the pixel size from
the run's calibration (the stage-plane size one pixel spans) when it has one."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rig.api.export import ExportError
from rig.core.files import replacing

SUFFIX = ".ome.tif"


def _tifffile() -> Any:
    try:
        import tifffile
    except ImportError:
        raise ExportError("OME-TIFF needs tifffile: pip install 'rig[formats]'") from None
    return tifffile


def export_ome_tiff(run: Any, path: str | Path, overwrite: bool = False) -> Path:
    """Write run's frames to path (a temp name renamed on success). Returns the path.

    Parameters: run (a rig.api.run.Run), path (the .ome.tif to write), overwrite. Raises
    ExportError for a run without frames, frames of changing size, or a missing tifffile."""
    tifffile = _tifffile()
    times, shape = [], None
    for frame in run.frames():  # a first pass for the times: the OME header precedes the planes
        shape = frame.image.shape if shape is None else shape
        if frame.image.shape != shape:
            raise ExportError(f"{run.path}: frame {frame.seq} is {frame.image.shape}, not {shape}: "
                              "an OME-TIFF stack holds frames of one size")
        times.append(frame.t_s)
    if shape is None:
        raise ExportError(f"{run.path}: no frames to export")
    metadata: dict[str, Any] = {"axes": "TYXS" if len(shape) == 3 else "TYX",
                                "Plane": {"DeltaT": [float(t - times[0]) for t in times],
                                          "DeltaTUnit": ["s"] * len(times)}}
    calibration = run.calibration
    if calibration is not None:
        size_um = 1e6 / calibration.scale
        metadata.update({"PhysicalSizeX": size_um, "PhysicalSizeXUnit": "µm",
                         "PhysicalSizeY": size_um, "PhysicalSizeYUnit": "µm"})

    def planes() -> Iterator[np.ndarray]:
        for frame in run.frames():
            yield frame.image

    with replacing(path, overwrite) as tmp:
        tifffile.imwrite(tmp, planes(), shape=(len(times), *shape), dtype=np.uint8, ome=True,
                         photometric="rgb" if len(shape) == 3 else "minisblack", metadata=metadata)
    return Path(path)
