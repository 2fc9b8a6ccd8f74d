"""Recordings that are not MCAP logs, read as logs: TIFF stacks (OME-TIFF, ImageJ, Micro-Manager),
Nikon `.nd2`, videos (AVI, MP4, MKV, MOV), HDF5 image datasets and folders of images.

A lab's old recordings come from Micro-Manager, NIS-Elements, camera viewers and Fiji; rig analyses
them as it analyses a foreign MCAP log (no expected values, the calibration from `--scale` and
`--center`). The kind is chosen by the file's content (magic bytes), not its name. A recording's
options ride on its path as a driver spec's do: `stack.tif?fps=30&channel=1&z=0`,
`run.h5?dataset=/entry/data/data`, `frames/?fps=25` (or `times=t.csv`, one time in s a line).

Frame times come from the file where it has them (OME `DeltaT`, Micro-Manager `ElapsedTime-ms`,
ND2 per-frame times, a video's packet timestamps), else from `fps`, and `frame_time_source` says
which, so the verdict can say when the times are nominal rather than measured. Every optional
package is imported only for its format, and a missing one is one line naming rig's extra."""
from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.interfaces import Frame
from ground.errors import BadInput
from rig.log import image_codecs, reader_caps
from rig.log.reader import LogReader
from rig.log.text import printable

__all__ = ["IMAGE_SUFFIXES", "OPTIONS", "RecordingError", "RecordingReader", "kind_of", "open_log", "split_options",
           "with_options"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm")
OPTIONS = {"fps", "channel", "z", "dataset", "times"}
NOMINAL = "nominal (fps given, not measured)"


class RecordingError(BadInput):
    """A recording that cannot be read as asked: missing package, ambiguous plane, no times."""


def split_options(spec: str | Path) -> tuple[Path, dict[str, str]]:
    """`path?key=value&...` -> (path, options); a path that exists as written keeps its `?`."""
    text = str(spec)
    if "?" not in text or Path(text).exists():
        return Path(text), {}
    path, _, query = text.partition("?")
    options = {}
    for part in filter(None, query.split("&")):
        key, sep, value = part.partition("=")
        if not sep or key not in OPTIONS:
            raise RecordingError(f"{printable(text)}: {printable(part)!r} is not an option of a recording "
                                 f"(known: {', '.join(sorted(OPTIONS))}, as key=value)")
        options[key] = value
    return Path(path), options


def with_options(spec: str | Path, options: dict[str, object]) -> str:
    """The path form of command-line options (--fps 30 -> `path?fps=30`): one way of giving them.
    Options already on the path are kept unless the flag sets the same key."""
    given = {key: str(value) for key, value in options.items() if value is not None}
    if not given:
        return str(spec)
    path, present = split_options(spec)
    merged = {**present, **given}
    return f"{path}?" + "&".join(f"{key}={value}" for key, value in merged.items())


def kind_of(path: Path) -> str:
    """mcap, tiff, nd2, hdf5, video or folder, from the content; '' when none of them."""
    if path.is_dir():
        return "folder"
    if not path.is_file():  # a FIFO or a device would block the read: LogReader refuses them by name
        return ""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError:
        return ""
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if head[:4] == b"\xda\xce\xbe\x0a":
        return "nd2"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "hdf5"
    if head[:4] == b"RIFF" and head[8:12] == b"AVI " or head[4:8] == b"ftyp" or head[:4] == b"\x1a\x45\xdf\xa3":
        return "video"
    return ""


def _need(module: str, extra: str) -> Any:
    try:
        return __import__(module)
    except ImportError:
        raise RecordingError(f"reading this recording needs the {module!r} package: "
                             f"pip install 'rig[{extra}]'") from None


@dataclass
class _Stream:
    """What a format gives: its frames (HxW or HxWxC arrays, any integer type), their times where
    the file has them, and what it said about itself."""

    frames: Iterator[np.ndarray]
    count: int | None
    times: list[float] | None
    time_source: str
    info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _check_size(shape: tuple[int, ...], what: str) -> None:
    """Declared dimensions capped before decoding, as MCAP images are."""
    height, width = int(shape[0]), int(shape[1])
    if height > reader_caps.MAX_IMAGE_SIDE or width > reader_caps.MAX_IMAGE_SIDE or height * width * 8 > reader_caps.MAX_IMAGE_BYTES:
        raise RecordingError(f"{what}: frames of {width}x{height} px, over the caps "
                             f"(reader_caps.MAX_IMAGE_SIDE, MAX_IMAGE_BYTES): not decoded")


def _plane(axes: str, shape: tuple[int, ...], options: dict[str, str], what: str) -> tuple[str, list]:
    """The index picking frames along T from an array of `axes` (e.g. TCZYX): one channel, one z."""
    index: list = []
    time_axis = ""
    for axis, size in zip(axes, shape):
        if axis in "YX" or axis == "S" and size in (3, 4):
            index.append(slice(None))
        elif axis in "TQI" and not time_axis:
            time_axis = axis
            index.append(slice(None))
        elif axis == "C" or axis == "Z" or size > 1:
            key = "channel" if axis == "C" else "z" if axis == "Z" else None
            if size == 1:
                index.append(0)
                continue
            if key is None or key not in options:
                raise RecordingError(f"{what}: holds {size} planes along {axis!r} (axes {axes}, shape "
                                     f"{'x'.join(map(str, shape))}): choose one with ?{key or axis.lower()}=N")
            chosen = int(options[key])
            if not 0 <= chosen < size:
                raise RecordingError(f"{what}: {key} {chosen} is not one of 0..{size - 1}")
            index.append(chosen)
        else:
            index.append(0)
    return time_axis, index


def _tiff(path: Path, options: dict[str, str]) -> _Stream:
    tifffile = _need("tifffile", "formats")
    try:
        with _library_log("tifffile") as said:
            tif = tifffile.TiffFile(path)
            series = tif.series[0]
            pages = list(tif.pages)
    except Exception as error:
        raise RecordingError(f"{path}: not a readable TIFF ({type(error).__name__}: {printable(error)})") from None
    axes, shape = series.axes, series.shape
    _check_size(shape[-2:] if axes[-1] != "S" else shape[-3:-1], str(path))
    info = {"format": "OME-TIFF" if tif.is_ome else "ImageJ TIFF" if tif.is_imagej
            else "Micro-Manager TIFF" if tif.is_micromanager else "TIFF", "axes": axes}
    size = path.stat().st_size
    whole = [p for p in pages if all(o + n <= size for o, n in zip(p.dataoffsets, p.databytecounts))]
    past_end = [line for line in said if "offset" in line or "missing" in line]  # pointed past the end, or fewer
    # frames than the metadata declares (which tifffile would zero)
    if past_end or len(whole) < len(pages):  # cut short: the whole pages are what is left
        return _damaged_tiff(path, options, tif, whole, info, printable(past_end[0]) if past_end else
                             f"{len(pages) - len(whole)} page(s) end past the file's end")
    notes = [f"tifffile: {printable(line)}" for line in said[:3]]  # kept off the terminal, said once
    if _single_planes(tif):  # one page a frame, each its own series (Micro-Manager-style writers)
        count = len(tif.series)
        times, source, more = _tiff_times(tif, pages, count, options)
        frames: Iterator[np.ndarray] = _pages_of(tif, str(path))
        return _Stream(frames, count, times, source, {**info, **more, "axes": "T" + axes}, notes)
    time_axis, index = _plane(axes, shape, options, str(path))
    try:
        data = series.asarray(out="memmap") if tif.is_uniform else series.asarray()
    except Exception as error:
        raise RecordingError(f"{path}: TIFF data cut short or unreadable ({type(error).__name__}: "
                             f"{printable(error)})") from None
    stack = data[tuple(index)]
    if not time_axis:
        stack = stack[np.newaxis]
    times, source, more = _tiff_times(tif, pages, stack.shape[0], options)
    return _Stream(iter(stack), stack.shape[0], times, source, {**info, **more}, notes)


@contextlib.contextmanager
def _library_log(name: str) -> Iterator[list[str]]:
    """A library's logged warnings kept (not printed): a damaged file's signs, said once as a note."""
    logger = logging.getLogger(name)
    said: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            said.append(record.getMessage())

    handler, propagate = Keep(logging.WARNING), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield said
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def _damaged_tiff(path: Path, options: dict[str, str], tif: Any, whole: list, info: dict, why: str) -> _Stream:
    """A TIFF cut short (a copy or an acquisition stopped): its whole pages in file order, with a
    note, as a truncated MCAP log is read up to its cut. The metadata that says which page is
    which plane may be what was lost, so a plane cannot be chosen in such a file."""
    if not whole:
        raise RecordingError(f"{path}: TIFF cut short or damaged, no whole frame in it ({why})")
    if any(key in options for key in ("channel", "z")) or whole[0].shape != whole[-1].shape:
        raise RecordingError(f"{path}: TIFF cut short or damaged ({why}): its planes cannot be told apart")
    times, source, more = _tiff_times(tif, whole, len(whole), options)

    def read() -> Iterator[np.ndarray]:
        for page in whole:
            try:
                yield page.asarray()
            except Exception as error:
                raise RecordingError(f"{path}: TIFF data cut short or unreadable ({type(error).__name__}: "
                                     f"{printable(error)})") from None

    return _Stream(read(), len(whole), times, source, {**info, **more, "axes": "T" + whole[0].axes},
                   [f"the TIFF is cut short or damaged ({why}): its {len(whole)} whole frame(s) read, the rest lost"])


def _single_planes(tif: Any) -> bool:
    """Several series of one 2-D plane each, the same shape and type: a stack written page by page."""
    series = tif.series
    return len(series) > 1 and all(s.shape == series[0].shape and s.dtype == series[0].dtype
                                   and s.axes in ("YX", "YXS") for s in series)


def _pages_of(tif: Any, what: str) -> Iterator[np.ndarray]:
    for series in tif.series:
        try:
            yield series.asarray()
        except Exception as error:
            raise RecordingError(f"{what}: TIFF data cut short or unreadable ({type(error).__name__}: "
                                 f"{printable(error)})") from None


def _tiff_times(tif: Any, pages: list, count: int, options: dict[str, str]) -> tuple[list[float] | None, str, dict]:
    """Per-frame times from OME DeltaT or Micro-Manager ElapsedTime-ms, with the pixel size."""
    info: dict = {}
    if tif.is_ome:
        xml = tif.ome_metadata or ""
        size = re.search(r'PhysicalSizeX="([0-9.eE+-]+)"', xml)
        unit = re.search(r'PhysicalSizeXUnit="([^"]+)"', xml)
        if size:
            scale = {"µm": 1e-6, "um": 1e-6, "nm": 1e-9, "mm": 1e-3, "m": 1.0}.get(unit.group(1) if unit else "µm")
            if scale:
                info["pixel_size_m"] = float(size.group(1)) * scale
        planes = re.findall(r"<(?:\w+:)?Plane\b([^>]*)>", xml)
        deltas = []
        for plane in planes:
            t, c, z = (re.search(rf'\b{k}="([^"]+)"', plane) for k in ("DeltaT", "TheC", "TheZ"))
            if t and (not c or c.group(1) == options.get("channel", "0")) and (not z or z.group(1) == options.get("z", "0")):
                deltas.append(float(t.group(1)))
        if len(deltas) == count:
            return deltas, "OME DeltaT", info
    if tif.is_micromanager or pages and 51123 in getattr(pages[0], "tags", {}):
        elapsed = []
        for page in pages:
            tag = page.tags.get(51123) if hasattr(page, "tags") else None  # MicroManagerMetadata
            value = tag.value if tag is not None else None
            if isinstance(value, str):
                try:
                    value = json.loads(value)
                except ValueError:
                    value = None
            if isinstance(value, dict) and "ElapsedTime-ms" in value:
                elapsed.append(float(value["ElapsedTime-ms"]) / 1e3)
        if len(elapsed) == count:
            return elapsed, "Micro-Manager ElapsedTime-ms", info
    if tif.is_imagej and tif.imagej_metadata and "finterval" in tif.imagej_metadata and "fps" not in options:
        interval = float(tif.imagej_metadata["finterval"])
        return [i * interval for i in range(count)], "ImageJ finterval (nominal)", info
    return None, "", info


def _nd2(path: Path, options: dict[str, str]) -> _Stream:
    """The chosen plane's frames read one by one (by sequence index, as NIS-Elements stores them),
    each with its own acquisition time: a T x Z file has a time per plane, not per time point."""
    nd2 = _need("nd2", "formats")
    try:
        with warnings.catch_warnings():  # the reader warns of a missing times table: said below
            warnings.simplefilter("ignore")
            with nd2.ND2File(path) as file:
                sizes = dict(file.sizes)
                loops = list(file.loop_indices)
                events = file.events(orient="records")
                volume = file.metadata.channels[0].volume if file.metadata.channels else None
    except Exception as error:
        raise RecordingError(f"{path}: not a readable ND2 file ({type(error).__name__}: {printable(error)})") from None
    axes, shape = "".join(sizes), tuple(sizes.values())
    _check_size((sizes.get("Y", 1), sizes.get("X", 1)), str(path))
    time_axis, index = _plane(axes, shape, options, str(path))
    chosen = {axis: pick for axis, pick in zip(axes, index) if isinstance(pick, int)}
    sequence = [k for k, loop in enumerate(loops)
                if all(at == chosen.get(axis, 0) for axis, at in loop.items() if axis != time_axis)]
    channel = chosen.get("C") if "C" in sizes and not any("C" in loop for loop in loops[:1]) else None
    stamps = {int(e["Index"]): e.get("Time [s]") for e in events if isinstance(e.get("Index"), (int, np.integer))}
    times = [stamps.get(k) for k in sequence]
    if not all(isinstance(t, (int, float)) and math.isfinite(t) for t in times):
        times = None  # an older file without its acquisition times: they then come from fps
    info: dict = {"format": "ND2", "axes": axes}
    if volume is not None and all(volume.axesCalibrated[:2]):  # an uncalibrated file says 1 um: not a size
        info["pixel_size_m"] = float(volume.axesCalibration[0]) * 1e-6

    def read() -> Iterator[np.ndarray]:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with nd2.ND2File(path) as file:
                    for k in sequence:  # a copy: the reader's frame is a view of a map closed at the end
                        frame = file.read_frame(k)
                        yield np.array(frame[channel] if channel is not None else frame)
        except RecordingError:
            raise
        except Exception as error:
            raise RecordingError(f"{path}: ND2 frame data cut short or unreadable ({type(error).__name__}: "
                                 f"{printable(error)})") from None

    return _Stream(read(), len(sequence), [float(t) for t in times] if times else None,
                   "ND2 frame times" if times else "", info)


def _hdf5(path: Path, options: dict[str, str]) -> _Stream:
    h5py = _need("h5py", "formats")
    file = h5py.File(path, "r")
    candidates: list[str] = []
    file.visititems(lambda name, obj: candidates.append("/" + name)
                    if isinstance(obj, h5py.Dataset) and obj.ndim in (3, 4) else None)
    name = options.get("dataset")
    if name is None:
        if len(candidates) != 1:
            listed = ", ".join(candidates) or "none"
            raise RecordingError(f"{path}: choose the image dataset with ?dataset=NAME (image stacks: {listed})")
        name = candidates[0]
    if name not in file or not isinstance(file[name], h5py.Dataset):
        raise RecordingError(f"{path}: no dataset {printable(name)!r} (image stacks: {', '.join(candidates) or 'none'})")
    data = file[name]
    _check_size(data.shape[1:3], f"{path}:{name}")
    return _Stream((data[i] for i in range(data.shape[0])), data.shape[0], None, "",
                   {"format": "HDF5", "dataset": name})


def _video(path: Path, options: dict[str, str]) -> _Stream:
    av = _need("av", "formats")
    try:
        container = av.open(str(path))
        stream = container.streams.video[0]
    except Exception as error:
        raise RecordingError(f"{path}: not a readable video ({type(error).__name__}: {printable(error)})") from None
    _check_size((stream.codec_context.height, stream.codec_context.width), str(path))
    notes: list[str] = []
    base = float(stream.time_base) if stream.time_base else None
    times: list[float] = []
    tables: dict[tuple[str, int], np.ndarray | None] = {}

    def decode() -> Iterator[np.ndarray]:
        try:
            for packet in container.demux(stream):
                try:
                    for frame in packet.decode():
                        stamp = frame.pts if frame.pts is not None else frame.dts
                        times.append(stamp * base if stamp is not None and base else math.nan)
                        yield _gray(av, frame, tables)
                except av.error.InvalidDataError:
                    notes.append("a corrupt packet of the video was skipped")
        finally:
            container.close()

    source = "video container timestamps"
    if stream.codec_context.name in ("rawvideo", "mjpeg") and path.suffix.lower() == ".avi":
        source += " (AVI: nominal, from the frame rate the file declares)"
    return _Stream(decode(), stream.frames or None, times, source,
                   {"format": f"video ({container.format.name}, {stream.codec_context.name})"}, notes)


LUMA_FIRST = ("gray", "yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "nv12", "nv21")


def _gray(av: Any, frame: Any, tables: dict[tuple[str, int], np.ndarray | None]) -> np.ndarray:
    """A decoded frame as 8-bit gray, equal to swscale's `to_ndarray(format="gray")`: for 8-bit
    formats whose first plane is luma, that plane through a 256-level table swscale itself makes
    from a ramp (once per format and colour range), which costs less than converting each frame."""
    plane = frame.planes[0] if frame.format.name in LUMA_FIRST else None
    if plane is None or plane.buffer_size < plane.line_size * frame.height:
        return frame.to_ndarray(format="gray")
    import cv2

    key = (frame.format.name, int(frame.color_range))
    if key not in tables:
        ramp = av.VideoFrame(256, 2, frame.format.name)
        ramp.color_range = frame.color_range
        levels = np.zeros((2, ramp.planes[0].line_size), np.uint8)
        levels[:, :256] = np.arange(256, dtype=np.uint8)
        ramp.planes[0].update(levels.tobytes())
        table = np.ascontiguousarray(ramp.to_ndarray(format="gray")[0])
        tables[key] = None if np.array_equal(table, np.arange(256)) else table  # full range: luma as it is
    luma = np.frombuffer(plane, np.uint8).reshape(frame.height, plane.line_size)[:, :frame.width]
    table = tables[key]
    return luma.copy() if table is None else cv2.LUT(luma, table)


def _video_span(path: Path) -> tuple[int, float | None, float | None] | None:
    """Frames and span of a video from its packets' timestamps, nothing decoded."""
    av = _need("av", "formats")
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            base = float(stream.time_base or 0)
            stamps = [packet.pts for packet in container.demux(stream) if packet.pts is not None]
    except Exception:  # a damaged container: the decoding pass says what is wrong
        return None
    if not stamps or not base:
        return None
    return len(stamps), 0.0, (max(stamps) - min(stamps)) * base


def _natural(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _folder(path: Path, options: dict[str, str]) -> _Stream:
    files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                   key=lambda p: _natural(p.name))
    if not files:
        raise RecordingError(f"{path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)}) and no .mcap logs")
    import cv2

    def read() -> Iterator[np.ndarray]:
        for file in files:
            image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise RecordingError(f"{file}: not a readable image")
            yield image

    return _Stream(read(), len(files), None, "", {"format": f"folder of {len(files)} images"})


READERS = {"tiff": _tiff, "nd2": _nd2, "hdf5": _hdf5, "video": _video, "folder": _folder}


def _times_file(spec: str) -> list[float]:
    try:
        with open(spec, newline="") as f:
            rows = [row for row in csv.reader(f) if row and not row[0].startswith("#")]
        values = [float(row[-1]) for row in rows if re.match(r"^-?[0-9.eE+-]+$", row[-1].strip())]
    except (OSError, ValueError) as error:
        raise RecordingError(f"times file {printable(spec)}: {printable(error)}") from None
    return values


class RecordingReader:
    """A recording in another format behind LogReader's interface (frames, metadata, summary,
    losses), so every offline command reads it as it reads a foreign MCAP log."""

    def __init__(self, spec: str | Path) -> None:
        self.path, self.options = split_options(spec)
        self.kind = kind_of(self.path)
        if self.kind not in READERS:
            raise RecordingError(f"{printable(self.path)}: not a log or a recording rig reads "
                                 "(MCAP, TIFF, ND2, HDF5, AVI/MP4/MKV/MOV, a folder of images)")
        self.complete = True
        self.losses: list[str] = []
        self.frame_time_source: str | None = None
        self._info: dict | None = None
        self._span: tuple[int, float | None, float | None] | None = None
        fps = self.options.get("fps")
        try:
            self._fps = float(fps) if fps is not None else None
        except ValueError:
            raise RecordingError(f"{self.path}: fps {printable(fps)!r} is not a number") from None
        if self._fps is not None and not (math.isfinite(self._fps) and 0 < self._fps <= 1e6):
            raise RecordingError(f"{self.path}: fps must be a positive frame rate, not {fps}")

    def __enter__(self) -> RecordingReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Nothing held open between calls: each stream opens and closes its file."""

    def _open(self) -> _Stream:
        return READERS[self.kind](self.path, self.options)

    def metadata(self) -> dict[str, dict]:
        """One record, `recording`: the format and what it said (pixel size, axes, dataset)."""
        if self._info is None:
            stream = self._open()
            self._info = {**stream.info, "path": str(self.path), "frames": stream.count}
            for note in stream.notes:  # what the file's opening found (a cut) is said before any frame
                self._note(note)
            if hasattr(stream.frames, "close"):
                stream.frames.close()
        return {"recording": dict(self._info)}

    def attachments(self) -> list[tuple[str, str, bytes]]:
        return []

    def verify(self) -> list[str]:
        for _ in self.frames():
            pass
        return self.losses

    def summary(self) -> dict:
        """Counts and span from what the file declares where it can (no frame decoded: a video's
        packets, a stack's planes and times), else from one pass over the frames."""
        if self._span is None:
            self._span = self._declared_span() or self._decoded_span()
        count, start, end = self._span
        return {"path": str(self.path), "complete": True, "messages": count,
                "topics": [{"topic": "/camera/image", "schema": self.metadata()["recording"].get("format", ""),
                            "encoding": self.kind, "count": count}],
                "start": start, "end": end, "duration": (end - start) if count else 0.0, "time_offset": 0.0}

    def _declared_span(self) -> tuple[int, float | None, float | None] | None:
        if self.kind == "video":
            return _video_span(self.path)
        if "times" in self.options:
            return None
        stream = self._open()
        if hasattr(stream.frames, "close"):
            stream.frames.close()
        count = stream.count
        if not count:
            return None
        if self._fps is not None:
            return count, 0.0, (count - 1) / self._fps
        if stream.times is not None and len(stream.times) >= count:
            return count, 0.0, float(stream.times[count - 1] - stream.times[0])
        return None

    def _decoded_span(self) -> tuple[int, float | None, float | None]:
        count, start, end = 0, None, None
        for frame in self.frames():
            count += 1
            start = frame.t if start is None else start
            end = frame.t
        return count, start, end

    def messages(self, topic: str) -> Iterator[tuple[float, dict]]:
        """A recording has images only: every other topic is empty."""
        return iter(())

    def frames(self, topic: str | None = None, also: dict[str, list] | None = None) -> Iterator[Frame]:
        """The frames in file order as mono8 (or rgb8), t in s from the first frame's time."""
        stream = self._open()
        times = stream.times
        if "times" in self.options:
            times, stream.time_source = _times_file(self.options["times"]), f"times file {self.options['times']}"
        if self._fps is not None and not stream.time_source.startswith("times file"):
            times, stream.time_source = None, NOMINAL
        elif not stream.time_source:
            if self._fps is None:
                raise RecordingError(f"{self.path}: the file holds no frame times: give the frame rate "
                                     "(?fps=N on the path) or a times file (?times=FILE)")
            stream.time_source = NOMINAL
        self.frame_time_source = stream.time_source
        to_8bit = image_codecs.Mono16Scaler()
        size = None
        first_t = None
        for i, image in enumerate(stream.frames):
            image = np.asarray(image)
            if image.ndim == 3 and image.shape[2] == 4:
                image = image[:, :, :3]
            if image.ndim == 3 and image.shape[2] == 3:
                image = np.ascontiguousarray(image.astype(np.uint8) if image.dtype == np.uint8
                                             else (image >> max(0, image.dtype.itemsize * 8 - 8)).astype(np.uint8))
                encoding = "rgb8"
            elif image.ndim == 2 and image.dtype == np.uint8:
                encoding = "mono8"
            elif image.ndim == 2 and image.dtype.kind in "ui":
                image, encoding = to_8bit(np.clip(image, 0, 65535).astype(np.uint16), "mono16")
            elif image.ndim == 2 and image.dtype.kind == "f":
                finite = image[np.isfinite(image)]
                top = float(finite.max()) if finite.size else 1.0
                image = np.clip(np.nan_to_num(image) * (255.0 / (top or 1.0)), 0, 255).astype(np.uint8)
                encoding = "mono8"
            else:
                raise RecordingError(f"{self.path}: frame {i} is {image.dtype} of shape {image.shape}: "
                                     "not an image rig reads")
            if size is None:
                size = image.shape[:2]
            elif image.shape[:2] != size:
                self._note(f"frame {i} is {image.shape[1]}x{image.shape[0]} px, not the stream's "
                           f"{size[1]}x{size[0]}: skipped")
                continue
            if stream.time_source == NOMINAL:
                t = i / self._fps
            elif times is not None and i < len(times):
                t = times[i]
            else:
                self._note(f"frame {i} and later have no time in the file: skipped")
                break
            if not math.isfinite(t):
                self._note(f"frame {i} has no valid time: skipped")
                continue
            first_t = t if first_t is None else first_t
            yield Frame(image=image, t=t - first_t, seq=i, encoding=encoding)
        for note in stream.notes:
            self._note(note)
        if size is None:
            raise RecordingError(f"{self.path}: holds no frames")

    def _note(self, line: str) -> None:
        if line not in self.losses:
            self.losses.append(line)


def open_log(spec: str | Path) -> Any:
    """A LogReader for an MCAP log, a RecordingReader for any other recording rig reads."""
    path, options = split_options(spec)
    kind = kind_of(path)
    if not options and (kind == "mcap" or kind == "" and (path.suffix.lower() == ".mcap" or not path.exists())):
        return LogReader(path)
    return RecordingReader(spec)
