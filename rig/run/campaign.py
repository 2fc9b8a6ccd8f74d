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
import fcntl
import hashlib
import itertools
import os
import random
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from rig.core.files import safe_name
from rig.run.campaign_manifest import (MANIFEST, MAX_PLANNED_RUNS, Campaign, CampaignError, PlannedRun, Setup,
                                       inside, load, planned_count, save)
from rig.run.experiment import RunOutcome, open_rig, run_protocol
from rig.run.params import label
from rig.run.protocol import (LoadedProtocol, ProtocolError, ProtocolScript, as_start_pose, build_protocol,
                              source_sha256)
from rig.run.stage_limits import check_profile

__all__ = ["MANIFEST", "MAX_PLANNED_RUNS", "Campaign", "CampaignError", "PlannedRun", "Setup", "build",
           "check_resumable", "execute", "load", "locked", "plan", "save", "setup"]
LOCK = ".campaign.lock"
CALIBRATION_COPY = "calibration.json"


@contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold the campaign folder's lock (an flock on DIR/.campaign.lock) for a run or resume; a
    second one on the same folder is refused at once, never queued."""
    if os.path.lexists(folder) and (folder.is_symlink() or not folder.is_dir()):
        raise CampaignError(f"--out-dir {folder}: not a folder (a campaign folder is never a link)")
    folder.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        raise CampaignError(f"{folder / LOCK}: cannot open the campaign's lock: {exc.strerror}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CampaignError(f"{folder}: another rig run is working on this campaign; wait for it to end") \
                from None
        yield
    finally:
        os.close(fd)  # releases the lock


def check_size(vary: dict[str, list[str]], repeat: int) -> None:
    """Refuse a plan over MAX_PLANNED_RUNS by counting it, before anything is built or loaded."""
    if repeat < 1:
        raise CampaignError(f"--repeat {repeat}: must be 1 or more")
    count = planned_count(vary, repeat)
    if count > MAX_PLANNED_RUNS:
        raise CampaignError(f"{count:.0f} runs planned ({' x '.join(str(len(v)) for v in vary.values()) or '1'} "
                            f"grid points x {repeat} repeats): a campaign has at most {MAX_PLANNED_RUNS}")


def setup(folder: Path, stage: str, camera: str, realtime: bool, calibration: str | Path | None) -> Setup:
    """How the campaign's runs run; a calibration is copied into the folder, so a resume uses the
    very file the first runs used and no path outside the folder is ever read from the manifest."""
    if calibration is None:
        return Setup(stage, camera, realtime, None, None)
    try:
        data = Path(calibration).read_bytes()
    except OSError as exc:
        raise CampaignError(f"--calibration {calibration}: cannot read: {exc.strerror}") from None
    copy = folder / CALIBRATION_COPY
    copy.unlink(missing_ok=True)  # a copy left by a start that failed its checks (the caller holds the lock)
    fd = os.open(copy, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return Setup(stage, camera, realtime, CALIBRATION_COPY, hashlib.sha256(data).hexdigest())


def plan(script: ProtocolScript, vary: dict[str, list[str]], repeat: int, shuffle: bool, seed: int,
         user: dict[str, str]) -> Campaign:
    """Every combination of the varied values (first key slowest), `repeat` times over (the whole
    grid, then again), shuffled with `seed` if asked. The size is checked before anything is built;
    the setup is the simulated rig's until the caller sets it (`setup`)."""
    check_size(vary, repeat)
    loaded = build_protocol(script)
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
    return Campaign(f"{name}-{stamp}", str(script.path), script.sha256, vary, repeat, shuffle, seed, user,
                    Setup("sim", "sim", False, None, None), runs)


def check_resumable(campaign: Campaign, folder: Path, protocol: str | Path, source: str,
                    given: dict[str, object]) -> None:
    """Resuming runs exactly as the campaign started: the same script (`source`, its text, by
    hash, checked before a line of it runs) and every option that changes a run (`given`: the
    ones named on the command line) as recorded; the first difference is refused, naming it."""
    if source_sha256(source) != campaign.sha256:
        raise CampaignError(f"{protocol}: not the script the campaign started with ({campaign.protocol}, sha256 "
                            "differs): resume with the same script, or start a new campaign in another folder")
    how = campaign.setup
    for option, value in given.items():
        if option == "calibration":
            try:
                digest = hashlib.sha256(Path(value).read_bytes()).hexdigest()
            except OSError as exc:
                raise CampaignError(f"--calibration {value}: cannot read: {exc.strerror}") from None
            if digest != how.calibration_sha256:
                raise CampaignError(f"--calibration {value}: the campaign ran with "
                                    f"{'no calibration' if how.calibration is None else 'another calibration'}; "
                                    "resume without --calibration")
        elif (recorded := campaign.seed if option == "seed" else getattr(how, option)) != value:
            raise CampaignError(f"--{option} {value}: the campaign ran with {option} {recorded!r}; "
                                f"resume without --{option} (a resume runs as the campaign started)")
    if how.calibration is not None:
        path = folder / inside(folder, how.calibration, "setup.calibration")
        if path.is_symlink() or not path.is_file() or \
                hashlib.sha256(path.read_bytes()).hexdigest() != how.calibration_sha256:
            raise CampaignError(f"{path}: the campaign's calibration is missing or changed (sha256 differs)")


def build(script: ProtocolScript, runs: list[PlannedRun]) -> list[LoadedProtocol]:
    """Each run's protocol, built from the script loaded once, once per distinct grid point (a
    bad value fails here, naming the run)."""
    built: dict[tuple, LoadedProtocol] = {}
    out = []
    for run in runs:
        key = tuple(sorted(run.params.items()))
        if key not in built:
            try:
                built[key] = build_protocol(script, run.params)
            except ProtocolError as exc:
                raise ProtocolError(f"run {run.index + 1} ({label(run.params)}): {exc}") from None
        out.append(built[key])
    return out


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


def execute(campaign: Campaign, folder: Path, script: ProtocolScript, *,
            progress_for: Callable[[PlannedRun], Callable | None] | None = None,
            on_done: Callable[[PlannedRun, RunOutcome], None] | None = None) -> list[RunOutcome]:
    """Run what is pending, booking each run in the manifest as it finishes.

    Every run uses the campaign's setup (stage, camera, clock, calibration) and seed. Whatever
    stops a run (Ctrl-C, a fault), its partial log is renamed NAME.mcap.partial, the manifest is
    saved, and the exception goes on. Returns the outcomes of the runs made now. The caller holds
    the folder's lock (`locked`)."""
    how, seed = campaign.setup, campaign.seed
    stage, camera, realtime = how.stage, how.camera, how.realtime
    calibration = folder / how.calibration if how.calibration else None
    todo = campaign.pending(folder)
    for run in todo:  # a log left by a hard kill, never booked: its frames kept aside, run again
        _set_aside(folder / run.log)
        run.status = "pending"
    built = list(zip(todo, build(script, todo)))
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
    if os.path.lexists(path):
        os.replace(path, path.with_name(path.name + ".partial"))
