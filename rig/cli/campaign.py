"""`rig run ... --vary/--repeat/--out-dir/--resume`: campaigns, and `--md`/`--param` on any run.

The parser's options live here so rig/cli/run.py only hands over; the work is rig.run.campaign.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from rig.cli.common import EXIT_OK, BadInput, Progress
from rig.log.text import printable


def add_campaign_options(run) -> None:
    """The options of `rig run` for user metadata, parameters and campaigns."""
    run.add_argument("--md", action="append", metavar="KEY=VALUE",
                     help="user metadata logged with the run (the `user` record), e.g. --md sample=tip-3 (repeatable)")
    run.add_argument("--param", action="append", metavar="KEY=VALUE",
                     help="a value for one of the protocol's PARAMS (repeatable)")
    run.add_argument("--vary", action="append", metavar="KEY=V1,V2",
                     help="campaign: run the protocol at each value of one of its PARAMS (repeatable: the grid)")
    run.add_argument("--repeat", type=int, metavar="N", help="campaign: run the whole grid N times (default 1)")
    run.add_argument("--shuffle", action="store_true", help="campaign: run the grid in a random order (by --seed)")
    run.add_argument("--out-dir", metavar="DIR", help="campaign: folder of its logs and campaign.json")
    run.add_argument("--resume", action="store_true", help="campaign: continue the one in --out-dir where it stopped")


def wants_campaign(args) -> bool:
    """Whether `rig run` was asked for a campaign rather than one run."""
    return bool(args.vary or args.repeat is not None or args.shuffle or args.out_dir or args.resume)


def user_metadata(args) -> dict[str, str]:
    """--md KEY=VALUE items as a dict (the log's `user` record)."""
    from rig.core.assignments import parse_assignments

    return parse_assignments(args.md, option="--md")


def run_params(args) -> dict[str, str]:
    """--param KEY=VALUE items as a dict (values for the protocol's PARAMS)."""
    from rig.core.assignments import parse_assignments

    return parse_assignments(args.param, option="--param")


def _vary(args) -> dict[str, list[str]]:
    """--vary KEY=V1,V2 items as the grid's axes (each value once), never the grid itself."""
    from rig.core.assignments import parse_axes

    return {k: list(dict.fromkeys(v)) for k, v in parse_axes(args.vary, option="--vary").items()}


RUN_DEFAULTS = {"stage": "sim", "camera": "sim", "realtime": False, "seed": 0}  # of the options a resume reuses


def fill_run_defaults(args) -> None:
    """The defaults of the options a campaign's resume takes from its manifest when not given."""
    for name, value in RUN_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)


def cmd_campaign(args) -> int:
    """Plan (or reload) the campaign, check every run against the limits, run what is pending;
    the folder's lock is held throughout, so a second run or resume on it is refused at once."""
    from rig.run import campaign as campaigns

    if not args.out_dir:
        raise BadInput("--vary, --repeat, --shuffle and --resume need --out-dir DIR (the campaign's folder)")
    if args.out or args.plot or args.live is not None or args.param:
        raise BadInput("a campaign names its own logs in --out-dir: drop --out/--plot/--live/--param "
                       "(vary a parameter with --vary KEY=V)")
    if args.resume and (args.vary or args.repeat is not None or args.shuffle or args.md):
        raise BadInput("--resume continues the campaign as planned: drop --vary/--repeat/--shuffle/--md")
    if not args.resume:
        campaigns.check_size(_vary(args), 1 if args.repeat is None else args.repeat)  # before anything loads
    folder = Path(args.out_dir)
    if args.resume and not os.path.lexists(folder / campaigns.MANIFEST):
        raise BadInput(f"--resume: {folder} holds no {campaigns.MANIFEST}: nothing to resume")
    with campaigns.locked(folder):
        return _campaign(args, folder)


def _campaign(args, folder: Path) -> int:
    from rig.run import campaign as campaigns
    from rig.run.protocol import load_script, read_source

    existing = campaigns.load(folder)
    if args.resume:
        if existing is None:
            raise BadInput(f"--resume: {folder} holds no {campaigns.MANIFEST}: nothing to resume")
        source = read_source(args.protocol)
        given = {name: getattr(args, name) for name in (*RUN_DEFAULTS, "calibration")
                 if getattr(args, name) is not None}
        campaigns.check_resumable(existing, folder, args.protocol, source, given)
        script = load_script(args.protocol, source)  # the very text hashed
        plan = existing
    else:
        if existing is not None:
            raise BadInput(f"{folder} holds a campaign already ({campaigns.MANIFEST}): --resume to continue it, "
                           "or choose another --out-dir")
        fill_run_defaults(args)
        script = load_script(args.protocol)
        plan = campaigns.plan(script, _vary(args), 1 if args.repeat is None else args.repeat, args.shuffle,
                              args.seed, user_metadata(args))
        plan.setup = campaigns.setup(folder, args.stage, args.camera, args.realtime, args.calibration)
    pending = plan.pending(folder)
    done = len(plan.runs) - len(pending)
    if not args.quiet:
        print(f"campaign {plan.id}: {len(plan.runs)} runs, {done} done, {len(pending)} to run; checking every "
              "run against the stage limits", file=sys.stderr)

    bars: list[Progress] = []

    def progress_for(run):
        """A progress line per run, labelled with its place in the campaign."""
        bars.append(Progress(f"run {run.index + 1}/{len(plan.runs)}", enabled=False if args.quiet else None,
                             plain_every=5.0))
        return bars[-1]

    def end_bar() -> None:
        """Close the run's bar line, so what is printed next starts a line of its own."""
        if bars:
            bars.pop().done()

    def on_done(run, outcome) -> None:
        """One line per finished run: its parameters, frames, RMSE and log."""
        end_bar()
        rmse = "  ".join(f"{p} RMSE {m['rmse']:.4g}" for p, m in outcome.metrics.items())
        params = printable(" ".join(f"{k}={v}" for k, v in run.params.items()))
        print(f"run {run.index + 1}/{len(plan.runs)} {params} repeat {run.repeat}: {outcome.frames} frames  {rmse}  "
              f"-> {folder / run.log}", flush=True)

    try:
        campaigns.execute(plan, folder, script, progress_for=progress_for, on_done=on_done)
    except BaseException:
        end_bar()
        left = len(plan.pending(folder))
        print(f"campaign stopped: {len(plan.runs) - left} of {len(plan.runs)} runs done; continue with: rig run "
              f"{printable(args.protocol)} --out-dir {printable(str(folder))} --resume", file=sys.stderr)
        raise
    print(f"campaign {plan.id}: {len(plan.runs)} runs done in {folder}")
    from rig.cli.summary import campaign_end

    campaign_end(folder, args.quiet)
    return EXIT_OK
