"""A campaign: one protocol over a grid of its parameters, repeated, one log per run, resumable.

The plan is fixed when the campaign starts and kept in DIR/campaign.json (the manifest): every
run's parameters, repeat number, log name and status. Each finished run is booked there at once
(written to a new file, then renamed over the old), so an interrupted campaign knows what is
done, and `--resume` runs only the rest: no run is made twice. A run cut short keeps its frames
as NAME.mcap.partial (not a log the catalogue lists) and is run again on resume.

Before the first motion of the first run, every planned run is built and checked against the
stage's limits, so a grid point the stage cannot do fails the campaign before anything moves.
"""
from __future__ import annotations

import datetime as dt
import hashlib
import itertools
import json
import os
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from ground.errors import BadInput
from rig.core.files import safe_name
from rig.run.experiment import RunOutcome, open_rig, run_protocol
from rig.run.params import label
from rig.run.protocol import LoadedProtocol, ProtocolError, as_start_pose, load_protocol
from rig.run.stage_limits import check_profile

MANIFEST = "campaign.json"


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
class Campaign:
    """The plan of a campaign and where it stands (the manifest's content)."""

    id: str
    protocol: str  # the script's path as given
    sha256: str  # of the script's source: resuming with another script is refused
    vary: dict[str, list[str]]
    repeat: int
    shuffle: bool
    seed: int
    user: dict[str, str]
    runs: list[PlannedRun] = field(default_factory=list)

    @property
    def varied(self) -> list[str]:
        """The names of the varied parameters, in --vary order."""
        return list(self.vary)

    def pending(self, folder: Path) -> list[PlannedRun]:
        """Runs not done yet (booked done but whose log is gone count as not done)."""
        return [r for r in self.runs if r.status != "done" or not (folder / r.log).exists()]


def plan(protocol: str | Path, vary: dict[str, list[str]], repeat: int, shuffle: bool, seed: int,
         user: dict[str, str]) -> Campaign:
    """Every combination of the varied values (first key slowest), `repeat` times over (the whole
    grid, then again), shuffled with `seed` if asked."""
    if repeat < 1:
        raise CampaignError(f"--repeat {repeat}: must be 1 or more")
    loaded = load_protocol(protocol)
    grid = [dict(zip(vary, combo)) for combo in itertools.product(*vary.values())] or [{}]
    order = [(point, r) for r in range(1, repeat + 1) for point in grid]
    if shuffle:
        random.Random(seed).shuffle(order)
    name = safe_name(loaded.protocol.name)
    runs = []
    for i, (point, r) in enumerate(order):
        tag = "_".join(p for p in (label(point), f"r{r}") if p)
        runs.append(PlannedRun(i, point, r, f"{name}_{i + 1:03d}_{safe_name(tag)}.mcap"))
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Campaign(f"{name}-{stamp}", str(protocol), loaded.sha256, vary, repeat, shuffle, seed, user, runs)


def load(folder: Path) -> Campaign | None:
    """The campaign the folder's manifest describes, None if it has none."""
    path = folder / MANIFEST
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        runs = [PlannedRun(**r) for r in data.pop("runs")]
        return Campaign(**data, runs=runs)
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise CampaignError(f"{path}: unreadable campaign manifest: {exc}") from None


def save(campaign: Campaign, folder: Path) -> None:
    """Write the manifest whole or not at all (a new file renamed over the old)."""
    path = folder / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.tmp")
    tmp.write_text(json.dumps(asdict(campaign), indent=2) + "\n")
    os.replace(tmp, path)


def check_resumable(campaign: Campaign, protocol: str | Path) -> None:
    """Resuming needs the same script: a changed one would make the campaign two experiments."""
    source = Path(protocol).read_bytes().decode(errors="replace")
    if hashlib.sha256(source.encode()).hexdigest() != campaign.sha256:
        raise CampaignError(f"{protocol}: changed since the campaign started (sha256 differs): resume with the "
                            "same script, or start a new campaign in another folder")


def build(campaign: Campaign, runs: list[PlannedRun]) -> list[LoadedProtocol]:
    """Each run's protocol, built with its parameters (a bad value fails here, naming the run)."""
    built = []
    for run in runs:
        try:
            built.append(load_protocol(campaign.protocol, run.params))
        except ProtocolError as exc:
            raise ProtocolError(f"run {run.index + 1} ({label(run.params)}): {exc}") from None
    return built


def preflight(built: list[tuple[PlannedRun, LoadedProtocol]], stage: str, camera: str, realtime: bool,
              seed: int) -> None:
    """Every run against the stage's limits, on a connected stage that is not moved; raises
    LimitError naming the run that does not fit."""
    if not built:
        return
    capture = built[0][1].protocol.capture
    _, stage_driver, _ = open_rig(stage, camera, capture, realtime, seed)
    try:
        stage_driver.connect()
        limits = stage_driver.limits()
        for run, loaded in built:
            where = f"{loaded.path} run {run.index + 1} ({label(run.params) or 'defaults'})"
            check_profile(loaded.protocol.profile, as_start_pose(loaded.protocol.start), limits, where=where)
            stage_driver.check(loaded.protocol.trajectory())
    finally:
        stage_driver.close()


def execute(campaign: Campaign, folder: Path, *, stage: str = "sim", camera: str = "sim", realtime: bool = False,
            seed: int = 0, calibration=None, progress_for: Callable[[PlannedRun], Callable | None] | None = None,
            on_done: Callable[[PlannedRun, RunOutcome], None] | None = None) -> list[RunOutcome]:
    """Run what is pending, booking each run in the manifest as it finishes.

    Whatever stops a run (Ctrl-C, a fault), its partial log is renamed NAME.mcap.partial, the
    manifest is saved, and the exception goes on. Returns the outcomes of the runs made now."""
    folder.mkdir(parents=True, exist_ok=True)
    todo = campaign.pending(folder)
    for run in todo:  # a log left by a hard kill, never booked: its frames kept aside, run again
        _set_aside(folder / run.log)
        run.status = "pending"
    built = list(zip(todo, build(campaign, todo)))
    preflight(built, stage, camera, realtime, seed)
    save(campaign, folder)
    outcomes = []
    for run, loaded in built:
        path = folder / run.log
        records = {"campaign": {"id": campaign.id, "index": run.index, "run": run.index + 1,
                                "runs": len(campaign.runs), "repeat": run.repeat, "varied": campaign.varied,
                                "manifest": MANIFEST}}
        try:
            outcome = run_protocol(loaded, stage=stage, camera=camera, out=path, calibration=calibration,
                                   realtime=realtime, seed=seed + run.index, metadata=campaign.user,
                                   records=records, progress=progress_for(run) if progress_for else None)
        except BaseException:
            _set_aside(path)
            run.status = "pending"
            save(campaign, folder)
            raise
        run.status, run.finished = "done", dt.datetime.now().isoformat(timespec="seconds")
        save(campaign, folder)
        outcomes.append(outcome)
        if on_done is not None:
            on_done(run, outcome)
    return outcomes


def _set_aside(path: Path) -> None:
    if path.exists():
        os.replace(path, path.with_name(path.name + ".partial"))
