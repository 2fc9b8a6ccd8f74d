"""A log opened from Python: what a run says about itself, its frames and its tables.

Nothing is read until asked for, and each table is read once (then kept): a Run holds no open
file, so many can be open at once and a notebook can keep one around.
"""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Hashable, Iterator

import numpy as np

from rig.core.calibration import Calibration
from rig.core.verdict import Verdict
from rig.log import outcome as outcomes
from rig.log import tables
from rig.log.outcome import logged_verdict
from rig.log.reader import LogReader
from rig.log.recordings import kind_of, open_log, split_options
from rig.api.table import Table

if TYPE_CHECKING:
    import pandas


@dataclass(frozen=True)
class RunFrame:
    """One camera frame: t_s on the run's time base, wall_time_ns, frame seq, the image (H x W uint8)."""

    t_s: float
    wall_time_ns: int
    seq: int
    image: np.ndarray


class Run:
    """One log, rig's own or foreign (ROS 2 / Foxglove images). Open it with `rig.open(path)`.

    Parameters: path (an MCAP file, or a recording rig reads: `stack.tif?fps=30`). Raises FileNotFoundError for a missing file and
    rig.log.reader.LogError for a file that is not MCAP.
    """

    def __init__(self, path: str | Path) -> None:
        self.spec = str(path)  # a recording's options ride on its path: `stack.tif?fps=30`
        self.path = split_options(path)[0]
        if not (self.path.is_file() or self.path.is_dir() and kind_of(self.path) == "folder"):
            raise FileNotFoundError(f"{self.path}: no such log")
        with open_log(self.spec) as reader:
            self.metadata: dict[str, dict] = reader.metadata()
            """Every metadata record, name -> values (rig logs: rig, clock, protocol, calibration, ...)."""
            self.summary: dict = reader.summary()
            """Topics with message counts, start/end and duration (LogReader.summary)."""
            self.time_base: tables.TimeBase = tables.time_base(reader, self.metadata)
            """How t_s relates to run time and wall time (rig.log.tables.TimeBase)."""
            self.notes: list[str] = list(reader.losses)
            """What could not be read (a damaged log), one line each; grows as tables are read."""
        self._tables: dict[str, Table] = {}
        self._prepared: dict[Any, Any] = {}  # AnalysisOptions.key() -> PreparedLog, for rig.analyze

    def prepared(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """make() once per key for this run: rig.analyze and rig.compare reuse the frames tracked
        under the same tracker options (AnalysisOptions.key()) instead of reading the log again."""
        if key not in self._prepared:
            self._prepared[key] = make()
        return self._prepared[key]

    def __repr__(self) -> str:
        return f"<Run {self.path.name}: {self.protocol or 'foreign log'}, {self.summary['messages']} messages>"

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Nothing to close (a Run holds no open file); kept so `with rig.open(...)` reads naturally."""

    # -- what the run says about itself ---------------------------------------------------

    @property
    def is_rig_log(self) -> bool:
        """True for a log rig recorded (it has the `rig` metadata record)."""
        return "rig" in self.metadata

    @property
    def protocol(self) -> str | None:
        """The protocol's name, None for a foreign log."""
        return self.metadata.get("protocol", {}).get("name")

    @property
    def params(self) -> dict:
        """The protocol parameters the run used (its PARAMS with the values given), {} if none."""
        return dict(self.metadata.get("params", {}))

    @property
    def user(self) -> dict:
        """The user's metadata (`rig run --md KEY=VALUE`), {} if none."""
        return dict(self.metadata.get("user", {}))

    @property
    def outcome(self) -> dict | None:
        """The run's logged outcome record (how it ended, its verdict), None where none was logged."""
        return self.metadata.get("outcome")

    @property
    def capture(self) -> dict | None:
        """A real-time run's capture counters (the `capture_path` record: frames delivered, dropped
        by the camera and by the capture buffer, stalls, longest interval; rig.run.capture), None
        for a run on a virtual clock (its frames were never buffered) or a foreign log."""
        values = self.metadata.get("capture_path")
        return dict(values) if isinstance(values, dict) else None

    @property
    def verdict(self) -> Verdict | None:
        """The run's own verdict as `rig info` shows it (`.trustworthy`, `.reasons`, `.line()`):
        its `verdict` record, or a run that did not finish; None where the log records none."""
        return logged_verdict(self.metadata, outcomes.read(self.metadata, self.complete))

    @property
    def calibration(self) -> Calibration | None:
        """The stage -> image calibration the run used, None for a foreign log."""
        values = self.metadata.get("calibration")
        return Calibration.from_dict(values) if values else None

    @property
    def wall_start(self) -> dt.datetime:
        """Wall-clock time (UTC) of t_s = 0: the profile start of a rig run."""
        return dt.datetime.fromtimestamp(self.time_base.start_ns / 1e9, tz=dt.timezone.utc)

    @property
    def complete(self) -> bool:
        """True if the log was closed cleanly."""
        return bool(self.summary["complete"])

    # -- frames -------------------------------------------------------------------------

    def frames(self, topic: str | None = None) -> Iterator[RunFrame]:
        """The camera frames, decoded one at a time as the loop asks (memory stays one frame).

        Parameters: topic (the image topic; default the log's only one). Yields RunFrame.
        """
        base = self.time_base
        with open_log(self.spec) as reader:
            for frame in reader.frames(topic):
                yield RunFrame(float(base.t_s(frame.t)), int(base.wall_ns(frame.t)), int(frame.seq), frame.image)
            self._note(reader)

    # -- tables -------------------------------------------------------------------------

    def table(self, family: str) -> Table:
        """One table (rig.log.tables.FAMILIES: estimates, expected, features, commands, actual,
        events), read on first use. Raises ValueError for an unknown family."""
        if family not in self._tables:
            with open_log(self.spec) as reader:
                self._tables[family] = Table(family, tables.read_family(reader, family, self.time_base))
                self._note(reader)
        return self._tables[family]

    @property
    def estimates(self) -> Table:
        """Per frame: the logged estimate of each parameter, its expected value, the error and flags."""
        return self.table("estimates")

    @property
    def expected(self) -> Table:
        """Per frame: the expected parameters, as logged."""
        return self.table("expected")

    @property
    def errors(self) -> Table:
        """Per frame: estimate minus expected per parameter (`<param>_error_<unit>`)."""
        est = self.estimates
        return est.select("errors", ["t_s", "wall_time_ns", "seq", *[c for c in est if "_error" in c]])

    @property
    def flags(self) -> Table:
        """Per frame: the estimator's flags, ';'-joined ('' when none)."""
        return self.estimates.select("flags", ["t_s", "wall_time_ns", "seq", "flags"])

    @property
    def features(self) -> Table:
        """Per frame: the tracked points (image-plane px, origin at the principal point, y up)."""
        return self.table("features")

    @property
    def commands(self) -> Table:
        """The setpoints sent to the stage: pose, velocity, segment."""
        return self.table("commands")

    @property
    def actual(self) -> Table:
        """The stage poses read back."""
        return self.table("actual")

    @property
    def events(self) -> Table:
        """The run's events (level, name, message)."""
        return self.table("events")

    def to_pandas(self, family: str = "estimates") -> "pandas.DataFrame":
        """One table as a DataFrame (default: the estimates, with expected, error and flags).

        Parameters: family (rig.log.tables.FAMILIES). Returns a pandas.DataFrame."""
        return self.table(family).to_pandas()

    def export(self, directory: str | Path, format: str = "csv", overwrite: bool = False) -> list[Path]:
        """Write every table to directory/<family>.<csv|parquet> (rig.api.export); an existing
        file only with overwrite. Returns the files."""
        from rig.api.export import export_run

        return export_run(self, directory, format, overwrite)

    def _note(self, reader: LogReader) -> None:
        for line in reader.losses:
            if line not in self.notes:
                self.notes.append(line)


def open_run(path: str | Path) -> Run:
    """`rig.open(path)`: a Run for a rig log or a foreign one.

    Parameters: path (an MCAP file, or a recording rig reads: `stack.tif?fps=30`). Returns a Run; raises FileNotFoundError or LogError."""
    return Run(path)
