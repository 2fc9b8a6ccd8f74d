"""The runs under a folder, listed, filtered and sorted: a catalogue kept in SQLite beside them.

The logs are the truth; the index (FOLDER/.rig-index.sqlite) only remembers what reading each
one gave, keyed by its path with its size and mtime. Any log whose size or mtime changed, or that
is new, is read again on the next listing; a vanished one is dropped; a missing, damaged or older
index is rebuilt. So a listing costs a stat per log plus reading the new ones. Reading a log takes
its metadata (from the index of a complete log), its summary and its /estimate and /expected
messages, whose RMSE per parameter is stored (scored as the run scored itself). A log that cannot
be read lists with status "unreadable", a damaged one "damaged": neither stops the listing.
"""
from __future__ import annotations

import datetime as dt
import json
import math
import os
import sqlite3
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from rig.core.assignments import AssignmentError, parse_assignments
from rig.core.series import MotionSeries
from rig.log import outcome as outcomes
from rig.log import tables
from rig.log.outcome import logged_verdict
from rig.log.reader import LogReader

INDEX_NAME = ".rig-index.sqlite"
SCHEMA_VERSION = 4  # bump when Entry changes: an index of another version is rebuilt (3: the verdict read right; 4: lag_s)
APPLICATION_ID = 0x72696749  # "rigI" in the SQLite header: a database without it is not rig's, never changed
TABLE = "CREATE TABLE logs (path TEXT PRIMARY KEY, size INTEGER, mtime_ns INTEGER, entry TEXT)"
VERDICTS = ("trustworthy", "untrustworthy")  # Entry.verdict; None: the log records none


@dataclass
class Entry:
    """What the catalogue knows of one log (all of it from the log)."""

    path: str  # relative to the catalogue's folder, '/'-separated
    status: str  # "ok", "damaged" (readable, something lost or not closed) or "unreadable"
    note: str = ""  # the first loss, or why it is unreadable
    started_ns: int | None = None  # Unix ns of the profile start (foreign logs: first frame)
    protocol: str | None = None
    estimator: str | None = None
    model: str | None = None
    frames: int = 0
    duration_s: float = 0.0
    params: dict = field(default_factory=dict)
    varied: list = field(default_factory=list)  # the parameters its campaign varied
    user: dict = field(default_factory=dict)
    campaign: dict = field(default_factory=dict)
    outcome: str | None = None
    verdict: str | None = None
    rmse: dict = field(default_factory=dict)  # param -> RMSE in the parameter's unit
    uncertainty: dict = field(default_factory=dict)  # param -> the estimate's scatter (rig.core.metrics.scatter)
    lag_s: dict = field(default_factory=dict)  # param -> lag of the estimate (s), where it moves

    @property
    def started(self) -> dt.datetime | None:
        """Local wall-clock time of the profile start."""
        return None if self.started_ns is None else dt.datetime.fromtimestamp(self.started_ns / 1e9)

    def shown_params(self) -> dict:
        """The varied parameters where a campaign says which, else all of them."""
        return {k: self.params[k] for k in self.varied if k in self.params} if self.varied else dict(self.params)

    def get(self, key: str) -> Any:
        """A field by name for --where and --sort: an Entry field, `name` (file name), `date`, a
        parameter, a user key, or dotted (`params.speed_um_s`, `user.sample`, `rmse.b1`)."""
        if "." in key:
            head, _, rest = key.partition(".")
            value = getattr(self, head, None) if head in self.__dataclass_fields__ else None
            return value.get(rest) if isinstance(value, dict) else None
        if key == "name":
            return Path(self.path).name
        if key == "date":
            return self.started_ns
        if key in self.__dataclass_fields__:
            return getattr(self, key)
        for where in (self.params, self.user, self.campaign):
            if key in where:
                return where[key]
        return None


# ---- reading one log -------------------------------------------------------------------------

def _word(value: Any) -> str | None:
    """An outcome or verdict record's value as one word (a dict gives its status-like key)."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, dict):
        for key in ("verdict", "status", "outcome", "result", "state"):
            if isinstance(value.get(key), str):
                return value[key]
        return None
    return str(value)


def _metrics(reader: LogReader, meta: dict, base: tables.TimeBase) -> dict[str, dict]:
    """The metrics per parameter (RMSE, uncertainty, lag, ...) of the logged estimates against the
    logged expectations, scored as the run scored itself (its segments' transients and the tail left out)."""
    rows = tables.per_frame(reader)
    if not len(rows.t) or not rows.params or not np.isfinite(rows.expected).any():
        return {}
    protocol = meta.get("protocol", {})
    series = MotionSeries(base.t_s(rows.t), rows.params, rows.estimated, rows.expected,
                          np.empty((len(rows.t), 0, 2)), [tuple(s) for s in protocol.get("segments", [])],
                          float(protocol.get("transient_s", 0.5)), protocol.get("duration_s"))
    return series.metrics()


def describe(path: Path, relative: str) -> Entry:
    """Read one log into an Entry; whatever goes wrong is the entry's status, never an exception."""
    try:
        with LogReader(path) as reader:
            meta = reader.metadata()
            summary = reader.summary()
            base = tables.time_base(reader, meta)
            metrics = _metrics(reader, meta, base) if "rig" in meta else {}
            losses = list(reader.losses)
            complete = reader.complete
    except Exception as error:  # noqa: BLE001 - an unreadable log is a row, not a failure
        return Entry(relative, "unreadable", f"{type(error).__name__}: {error}".splitlines()[0][:300])
    image = [t["count"] for t in summary["topics"] if "Image" in t["schema"]]
    outcome = meta.get("outcome")
    logged = logged_verdict(meta, outcomes.read(meta, complete))  # as `rig info` reads it
    verdict = None if logged is None else VERDICTS[0] if logged.trustworthy else VERDICTS[1]
    campaign = meta.get("campaign", {})
    status = "ok" if complete and not losses else "damaged"
    note = losses[0] if losses else ("" if complete else "not closed cleanly (cut short)")
    return Entry(relative, status, note[:300], base.start_ns, meta.get("protocol", {}).get("name"),
                 meta.get("estimator", {}).get("name"), meta.get("estimator", {}).get("model"),
                 max(image, default=0), float(summary["duration"] or 0.0), dict(meta.get("params", {})),
                 list(campaign.get("varied", [])), dict(meta.get("user", {})), dict(campaign), _word(outcome),
                 verdict, _finite(metrics, "rmse"), _finite(metrics, "uncertainty"), _finite(metrics, "lag_s"))


def _finite(metrics: dict[str, dict], key: str) -> dict[str, float]:
    """One metric per parameter, where it is a finite number."""
    values = {p: m.get(key) for p, m in metrics.items()}
    return {p: v for p, v in values.items() if v is not None and math.isfinite(v)}


# ---- the index ---------------------------------------------------------------------------------

@dataclass
class Refresh:
    """What a refresh did: logs read (new or changed), reused from the index, dropped, and seconds."""

    read: int = 0
    reused: int = 0
    dropped: int = 0
    seconds: float = 0.0


def log_files(folder: Path) -> list[Path]:
    """Every *.mcap below folder, sorted (the index file and hidden folders aside)."""
    found = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [Path(root) / f for f in files if f.endswith(".mcap") and not f.startswith(".")]
    return sorted(found)


class Catalogue:
    """The catalogue of one folder. Parameters: folder (an existing directory)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"{self.folder}: no such folder")
        self.index_path = self.folder / INDEX_NAME
        self.notes: list[str] = []  # why the index is kept in memory, if it is
        self._db = self._open()

    def _open(self) -> sqlite3.Connection:
        """The index, made anew if missing, damaged or of another schema. In memory instead (the
        listing still works, only slower next time; `notes` says why) when the folder cannot be
        written, when the index is not a regular file (never followed through a link) or is a
        database rig did not make (never changed), and for a folder without logs (none left)."""
        path = self.index_path
        if not os.path.lexists(path):
            if not log_files(self.folder):
                return _memory()
        elif path.is_symlink() or not path.is_file():
            return self._aside(f"{path}: not a regular file; the index is kept in memory (never used through a link)")
        for attempt in range(2):
            try:
                db = sqlite3.connect(path, timeout=10.0)
                if not _is_rigs(db):
                    db.close()
                    return self._aside(f"{path}: a database rig did not make; left as it is, the index is kept in "
                                       "memory")
                version = db.execute("PRAGMA user_version").fetchone()[0]
                if version != SCHEMA_VERSION:
                    db.execute("DROP TABLE IF EXISTS logs")
                    db.execute(TABLE)
                    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                    db.commit()
                db.execute("SELECT count(*) FROM logs").fetchone()
                return db
            except sqlite3.DatabaseError:
                if attempt == 0:
                    try:
                        path.unlink()
                        continue
                    except OSError:
                        pass
                break
        return _memory()

    def _aside(self, note: str) -> sqlite3.Connection:
        self.notes.append(note)
        return _memory()

    def close(self) -> None:
        """Close the index (the folder's logs are never held open)."""
        self._db.close()

    def __enter__(self) -> "Catalogue":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def refresh(self, progress: Callable[[int, int], None] | None = None) -> Refresh:
        """Bring the index up to date with the logs (read the new and changed, drop the vanished).

        Parameters: progress (called with (done, to read) while reading logs). Returns a Refresh."""
        start = time.perf_counter()
        known = {p: (s, m) for p, s, m, text in self._db.execute("SELECT path, size, mtime_ns, entry FROM logs")
                 if _entry(p, text) is not None}  # a row that is not a valid entry: its log read again
        stale: list[tuple[Path, str, int, int]] = []
        present = set()
        for path in log_files(self.folder):
            relative = path.relative_to(self.folder).as_posix()
            present.add(relative)
            try:
                st = path.stat()
            except OSError:
                continue
            if known.get(relative) != (st.st_size, st.st_mtime_ns):
                stale.append((path, relative, st.st_size, st.st_mtime_ns))
        gone = [p for (p,) in self._db.execute("SELECT path FROM logs") if p not in present]
        stats = Refresh(dropped=len(gone), reused=len(present) - len(stale))
        try:
            self._db.executemany("DELETE FROM logs WHERE path = ?", [(p,) for p in gone])
            for n, (path, relative, size, mtime) in enumerate(stale):
                entry = describe(path, relative)
                self._db.execute("INSERT OR REPLACE INTO logs VALUES (?, ?, ?, ?)",
                                 (relative, size, mtime, json.dumps(asdict(entry), allow_nan=False)))
                stats.read += 1
                if progress is not None:
                    progress(n + 1, len(stale))
                if n % 50 == 49:
                    self._db.commit()
            self._db.commit()
        except sqlite3.OperationalError:  # read-only folder or a locked index: list without keeping
            self._db.rollback()
            raise
        stats.seconds = time.perf_counter() - start
        return stats

    def entries(self) -> list[Entry]:
        """Every indexed log (call refresh() first for the folder as it is now), by path; the path
        is the row's key, never what the stored entry says."""
        rows = self._db.execute("SELECT path, entry FROM logs ORDER BY path").fetchall()
        return [e for e in (_entry(p, text) for p, text in rows) if e is not None]


def _memory() -> sqlite3.Connection:
    db = sqlite3.connect(":memory:")
    db.execute(TABLE)
    return db


def _is_rigs(db: sqlite3.Connection) -> bool:
    """Whether a database is rig's index (or a new, empty file that will become one)."""
    if db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID:
        return True
    return db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0 or (
        db.execute("PRAGMA application_id").fetchone()[0] == 0
        and [r[0] for r in db.execute("SELECT name FROM sqlite_master")] == ["logs", "sqlite_autoindex_logs_1"]
        and [r[1] for r in db.execute("PRAGMA table_info(logs)")] == ["path", "size", "mtime_ns", "entry"])


_KINDS = {"str": str, "int": int, "float": (int, float), "dict": dict, "list": list}


def _entry(path: object, text: object) -> Entry | None:
    """The stored entry of `path` if it is one rig wrote (every field of its type), else None."""
    try:
        data = json.loads(text) if isinstance(text, str) else None
    except ValueError:
        return None
    if not isinstance(path, str) or not isinstance(data, dict) or not set(data) <= set(Entry.__dataclass_fields__):
        return None
    for name, f in Entry.__dataclass_fields__.items():
        if name not in data:
            continue
        value, kinds = data[name], str(f.type).replace(" ", "").split("|")
        if value is None and "None" in kinds:
            continue
        if isinstance(value, bool) or not any(isinstance(value, _KINDS[k]) for k in kinds if k in _KINDS):
            return None
    if data.get("status") not in ("ok", "damaged", "unreadable") or data.get("verdict") not in (None, *VERDICTS):
        return None
    data["path"] = path
    try:
        return Entry(**data)
    except TypeError:
        return None


# ---- selection ---------------------------------------------------------------------------------

def _matches(value: Any, wanted: str) -> bool:
    """One --where value against a field: equal as text, or as numbers (4 matches 4.0); a list of
    alternatives separated by '|'."""
    if value is None:
        return False
    for option in wanted.split("|"):
        if str(value) == option:
            return True
        try:
            if float(value) == float(option):
                return True
        except (TypeError, ValueError):
            pass
    return False


def parse_since(text: str | None, option: str = "--since") -> dt.datetime | None:
    """`2026-12-01` or `2026-12-01T14:00` (local time) -> datetime; a bad one names the form."""
    if text is None:
        return None
    try:
        return dt.datetime.fromisoformat(text)
    except ValueError:
        raise AssignmentError(f"{option} {text!r}: expected a date or time like 2026-12-01 or 2026-12-01T14:00") from None


def select(entries: Iterable[Entry], where: list[str] | None = None, since: str | None = None,
           until: str | None = None, sort: str | None = None) -> list[Entry]:
    """Entries matching every --where KEY=VALUE, started in [since, until), sorted by `sort` (a
    key as Entry.get takes, '-' in front for descending; default date). Missing values sort last."""
    wanted = parse_assignments(where, option="--where")
    lower, upper = parse_since(since), parse_since(until, "--until")
    out = []
    for e in entries:
        if not all(_matches(e.get(k), v) for k, v in wanted.items()):
            continue
        started = e.started
        if lower is not None and (started is None or started < lower):
            continue
        if upper is not None and (started is None or started >= upper):
            continue
        out.append(e)
    key = (sort or "date").lstrip("-")
    descending = (sort or "").startswith("-")
    present = [e for e in out if e.get(key) is not None]
    missing = [e for e in out if e.get(key) is None]

    def order(e: Entry):
        """Numbers before text, so 10 sorts after 9."""
        v = e.get(key)
        return (0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0.0, str(v))

    present.sort(key=lambda e: (order(e), e.path), reverse=descending)
    return present + missing


def select_logs(items: list[str], where: list[str] | None, since: str | None = None,
                until: str | None = None) -> list[Path]:
    """The logs of folders (through their catalogues) and files matching the filters, readable
    ones only, in date order; what `rig analyze DIR --where k=v` analyses."""
    paths: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            with Catalogue(path) as catalogue:
                catalogue.refresh()
                found = catalogue.entries()
            base = path
        else:
            found, base = [describe(path, path.name)], path.parent
        chosen = select([e for e in found if e.status != "unreadable"], where, since, until)
        paths += [base / e.path for e in chosen]
    return paths
