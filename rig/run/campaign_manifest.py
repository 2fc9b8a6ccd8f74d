"""A campaign's manifest, DIR/campaign.json: its plan, how it runs, and where each run stands.

The manifest is input like any file a user hands rig: a resume reads it back, so every field is
checked for its type and every log name for staying inside the campaign folder (a plain file
name, as archive extractors insist on), and a manifest that fails is bad input naming the field.
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ground.errors import BadInput

MANIFEST = "campaign.json"
MAX_PLANNED_RUNS = 10_000  # runs one campaign may plan: a larger grid is refused before any protocol loads
STATUSES = ("pending", "done", "failed")
_SHA256 = re.compile(r"[0-9a-f]{64}")


class CampaignError(BadInput):
    """A campaign that cannot start or resume as asked; the message says why and what to do."""


@dataclass
class PlannedRun:
    """One run of the plan: the parameters varied, which repeat, its log and whether it is done."""

    index: int  # position in the running order, from 0
    params: dict[str, str]  # the varied parameters' values, as given
    repeat: int  # 1..repeats
    log: str  # file name in the campaign folder
    status: str = "pending"  # "pending" | "done" | "failed"
    finished: str | None = None  # local ISO time the run was booked done


@dataclass
class Setup:
    """How every run of the campaign runs: a resume reuses it, and refuses to run otherwise."""

    stage: str  # driver spec, e.g. "sim" or "pi:/dev/ttyUSB0"
    camera: str
    realtime: bool  # paced in real time (a virtual clock otherwise, on simulated hardware)
    calibration: str | None  # file name of the campaign's copy of the calibration, inside DIR
    calibration_sha256: str | None


@dataclass
class Campaign:
    """The plan of a campaign and where it stands (the manifest's content)."""

    id: str
    protocol: str  # the script's path as given when the campaign started (never loaded from here)
    sha256: str  # of the script's source: resuming with another script is refused
    vary: dict[str, list[str]]
    repeat: int
    shuffle: bool
    seed: int
    user: dict[str, str]
    setup: Setup
    runs: list[PlannedRun] = field(default_factory=list)

    @property
    def varied(self) -> list[str]:
        """The names of the varied parameters, in --vary order."""
        return list(self.vary)

    def pending(self, folder: Path) -> list[PlannedRun]:
        """Runs not done yet (booked done but whose log is gone count as not done)."""
        return [r for r in self.runs if r.status != "done" or not os.path.lexists(folder / r.log)]


def inside(folder: Path, name: object, what: str) -> str:
    """`name` if it is a plain file name in `folder` (no separator, not `.`/`..`, not hidden)."""
    if not isinstance(name, str) or not name or name in (".", "..") or name.startswith(".") \
            or "/" in name or "\\" in name or "\0" in name or Path(name).is_absolute():
        raise CampaignError(f"{folder / MANIFEST}: {what} {name!r} is not a file name inside {folder}")
    return name


def load(folder: Path) -> Campaign | None:
    """The campaign the folder's manifest describes, None if it has none; a manifest that is not
    one rig wrote (a link, bad JSON, a wrong field) is a CampaignError naming what is wrong."""
    path = folder / MANIFEST
    if not os.path.lexists(path):
        return None
    if path.is_symlink() or not path.is_file():
        raise CampaignError(f"{path}: not a regular file: a campaign manifest is never read through a link")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CampaignError(f"{path}: unreadable campaign manifest: {exc}") from None
    return _campaign(data, folder)


def save(campaign: Campaign, folder: Path) -> None:
    """Write the manifest whole or not at all (a new file renamed over the old)."""
    path = folder / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.tmp")
    tmp.unlink(missing_ok=True)  # never written through a link someone left there
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(asdict(campaign), indent=2) + "\n")
    os.replace(tmp, path)


def _campaign(data: object, folder: Path) -> Campaign:
    where = f"{folder / MANIFEST}"
    record = _record(data, Campaign, where)
    vary = _str_lists(record["vary"], f"{where}: vary")
    runs = record["runs"]
    if not isinstance(runs, list):
        raise CampaignError(f"{where}: runs must be a list, got {type(runs).__name__}")
    if len(runs) > MAX_PLANNED_RUNS:
        raise CampaignError(f"{where}: {len(runs)} runs planned, more than the {MAX_PLANNED_RUNS} a campaign may have")
    planned = [_run(r, folder, f"{where}: runs[{i}]") for i, r in enumerate(runs)]
    logs = [r.log for r in planned]
    if len(set(logs)) != len(logs):
        raise CampaignError(f"{where}: two runs share one log name")
    if [r.index for r in planned] != list(range(len(planned))):
        raise CampaignError(f"{where}: runs[].index must count 0, 1, 2, ... in order")
    setup = _record(record["setup"], Setup, f"{where}: setup")
    for name in ("stage", "camera"):
        _typed(setup[name], str, f"{where}: setup.{name}")
    _typed(setup["realtime"], bool, f"{where}: setup.realtime")
    if setup["calibration"] is not None:
        inside(folder, setup["calibration"], "setup.calibration")
        _sha(setup["calibration_sha256"], f"{where}: setup.calibration_sha256")
    for name in ("id", "protocol"):
        _typed(record[name], str, f"{where}: {name}")
    _sha(record["sha256"], f"{where}: sha256")
    _count(record["repeat"], f"{where}: repeat")
    _typed(record["shuffle"], bool, f"{where}: shuffle")
    _typed(record["seed"], int, f"{where}: seed")
    user = _str_dict(record["user"], f"{where}: user")
    return Campaign(record["id"], record["protocol"], record["sha256"], vary, record["repeat"], record["shuffle"],
                    record["seed"], user, Setup(**setup), planned)


def _run(data: object, folder: Path, where: str) -> PlannedRun:
    record = _record(data, PlannedRun, where, optional=("status", "finished"))
    run = PlannedRun(**record)
    _typed(run.index, int, f"{where}.index")
    _str_dict(run.params, f"{where}.params")
    _count(run.repeat, f"{where}.repeat")
    inside(folder, run.log, f"{where.rsplit(': ', 1)[-1]}.log")
    if not run.log.endswith(".mcap"):
        raise CampaignError(f"{where}.log {run.log!r}: a run's log ends in .mcap")
    if run.status not in STATUSES:
        raise CampaignError(f"{where}.status {run.status!r}: expected one of {', '.join(STATUSES)}")
    if run.finished is not None:
        _typed(run.finished, str, f"{where}.finished")
    return run


def _record(data: object, kind: type, where: str, optional: tuple[str, ...] = ()) -> dict:
    if not isinstance(data, dict):
        raise CampaignError(f"{where}: expected an object, got {type(data).__name__}")
    names = [f.name for f in fields(kind)]
    unknown = sorted(set(data) - set(names))
    missing = [n for n in names if n not in data and n not in optional]
    if unknown or missing:
        raise CampaignError(f"{where}: " + "; ".join(
            ([f"unknown field(s) {', '.join(map(repr, unknown))}"] if unknown else [])
            + ([f"missing field(s) {', '.join(missing)} (a manifest of an older rig records no setup: "
                "start a new campaign)"] if missing else [])))
    return dict(data)


def _typed(value: object, kind: type, where: str) -> None:
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise CampaignError(f"{where}: expected {kind.__name__}, got {type(value).__name__} {value!r:.60}")


def _count(value: object, where: str) -> None:
    _typed(value, int, where)
    if not 1 <= value <= MAX_PLANNED_RUNS:
        raise CampaignError(f"{where}: {value} is not in 1..{MAX_PLANNED_RUNS}")


def _sha(value: object, where: str) -> None:
    if not isinstance(value, str) or not _SHA256.fullmatch(value):
        raise CampaignError(f"{where}: expected a sha256 hex digest, got {value!r:.80}")


def _str_dict(value: object, where: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        raise CampaignError(f"{where}: expected an object of strings")
    return value


def _str_lists(value: object, where: str) -> dict[str, list[str]]:
    if not isinstance(value, dict) or not all(
            isinstance(k, str) and isinstance(v, list) and all(isinstance(x, str) for x in v) for k, v in value.items()):
        raise CampaignError(f"{where}: expected an object of lists of strings")
    return value


def planned_count(vary: dict[str, list[str]], repeat: int) -> float:
    """How many runs a grid plans (as a float, so a huge grid is counted, not built)."""
    return math.prod(float(len(v)) for v in vary.values()) * repeat
