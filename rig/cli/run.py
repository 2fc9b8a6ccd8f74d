"""`rig run`, `rig calibrate` and `rig sim`: the commands that drive hardware (or its simulators)."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from drivers.registry import camera_help, stage_help
from rig.cli.campaign import (add_campaign_options, cmd_campaign, fill_run_defaults, run_params, user_metadata,
                              wants_campaign)
from rig.cli.common import EXIT_OK, BadInput, Progress, verdict_code
from rig.cli.live import add_live_options
from rig.cli.outputs import Output, add_overwrite_option, check_outputs


def cmd_run(args) -> int:
    if wants_campaign(args):
        return cmd_campaign(args)
    fill_run_defaults(args)
    from rig.cli.live import start_live
    from rig.report.plots import plot_series
    from rig.report.tables import metrics_table
    from rig.core.files import LogFile, replacing
    from rig.log.text import printable
    from rig.run.calibrate import load_calibration
    from rig.run.experiment import fresh_log, run_protocol
    from rig.run.protocol import load_protocol

    inputs = [("protocol", args.protocol)] + ([("calibration", args.calibration)] if args.calibration else [])
    outputs = [Output("--out", args.out, make_folder=True), Output("--plot", args.plot, (".png",))]
    check_outputs(outputs, inputs, args.overwrite)  # before the protocol runs a line
    calibration = load_calibration(args.calibration) if args.calibration else None
    loaded = load_protocol(args.protocol, run_params(args))
    name = printable(loaded.protocol.name)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    log = LogFile(args.out, args.overwrite) if args.out else fresh_log(loaded.protocol.name)
    plot_path = Path(args.plot) if args.plot else log.path.with_suffix(".png")
    try:
        if not args.plot:  # the plot beside the log is an output as well
            check_outputs([Output("--plot (beside the log)", plot_path, (".png",))],
                          [*inputs, ("log", log.path)], args.overwrite)
        live = start_live(args, name=f"rig run {name}")  # a bad --live: exit 2, nothing moved
    except BaseException:
        log.abandon()
        raise
    progress = Progress(name, enabled=False if args.quiet else None, plain_every=5.0)
    try:
        outcome = run_protocol(loaded, stage=args.stage, camera=args.camera, out=log,
                               calibration=calibration, realtime=args.realtime, seed=args.seed,
                               progress=progress, live=live, metadata=user_metadata(args))
    finally:
        progress.done()
        log.abandon()  # released; removed if the run was refused before recording began
        if live is not None:
            live.close()
        if log.path.exists() and not args.quiet:
            print(f"log: {log.path}", file=sys.stderr)
    print(f"{name}: {outcome.frames} frames ({outcome.dropped} dropped), estimator {outcome.estimator}, "
          f"model {outcome.model}")
    print(metrics_table(outcome.metrics, um_per_px=1e6 / outcome.calibration.scale))
    for note in outcome.notes:
        print(f"note: {note}")
    if outcome.outcome is not None and outcome.outcome.status != "complete":
        print(f"outcome: {outcome.outcome.line()}")
    if outcome.capture is not None:
        print(f"capture: {outcome.capture.line()}")
    print(f"verdict: {outcome.verdict.line()}")
    with replacing(plot_path, args.overwrite) as tmp:
        plot_series(tmp, f"{outcome.protocol}: {outcome.estimator} / {outcome.model}", outcome.series)
    if not args.quiet:
        print(f"plot: {plot_path}")
    return verdict_code([outcome.verdict])


def cmd_calibrate(args) -> int:
    from rig.core.files import replacing
    from rig.run.calibration_session import calibrate_protocol
    from rig.run.protocol import load_protocol

    check_outputs([Output("--out", args.out, (".json",))], [("protocol", args.protocol)], args.overwrite)
    loaded = load_protocol(args.protocol)
    centre_xy = None
    if args.center:
        try:
            centre_xy = tuple(float(v) * 1e-6 for v in args.center.split(","))
            x, y = centre_xy
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError
        except ValueError:
            raise BadInput(f"--center {args.center!r}: expected X,Y in um, e.g. --center 50,50") from None
    if not (0 < args.span <= 1e6 and 1 <= args.grid <= 15):
        raise BadInput(f"--span must be in (0, 1e6] um and --grid 1..15, got {args.span}, {args.grid}")
    result, hardware = calibrate_protocol(loaded, stage=args.stage, camera=args.camera, realtime=args.realtime,
                                          seed=args.seed, span=args.span * 1e-6, points=args.grid,
                                          centre_xy=centre_xy)
    with replacing(args.out, args.overwrite) as tmp:
        result.save(tmp, hardware)
    print(f"calibration: {result.summary()}")
    if not args.quiet:
        print(f"written to {args.out}; use it with: rig run PROTOCOL --calibration {args.out}")
    return EXIT_OK


def cmd_sim(args) -> int:
    if args.device == "pi":
        from simulators.pi_gcs_sim import main as pi_main
        return pi_main(args.rest)
    from simulators.ur_sim import main as ur_main
    return ur_main(args.rest)


def add_commands(sub) -> None:
    """run, calibrate and sim."""
    run = sub.add_parser("run", help="run a protocol script and log it to MCAP",
                         description="Run PROTOCOL on the chosen stage and camera (default: the simulated rig), "
                                     "log everything to MCAP, print expected vs estimated, write a PNG plot.")
    run.add_argument("protocol", help="protocol script, e.g. protocols/nanocube_translation_x.py")
    # --stage, --camera, --realtime, --seed default to None: a campaign's resume tells given from not given
    run.add_argument("--stage", help=f"{stage_help()} (default: sim)")  # from the driver tables
    run.add_argument("--camera", help=f"{camera_help()} (default: sim)")
    run.add_argument("-o", "--out", help="MCAP file to write (default: logs/<protocol>_<time>.mcap)")
    run.add_argument("--plot", help="PNG plot to write (default: next to the log)")
    run.add_argument("--realtime", action="store_true", default=None, help="pace a simulated run in real time")
    run.add_argument("--quiet", action="store_true", help="no progress line or file notices (for scripts)")
    add_overwrite_option(run)
    add_live_options(run)
    run.add_argument("--seed", type=int, help="random seed of the simulated rig (default 0)")
    run.add_argument("--calibration", metavar="JSON", help="measured calibration from `rig calibrate` (default: "
                                                          "the protocol's capture view)")
    add_campaign_options(run)
    run.set_defaults(func=cmd_run)

    cal = sub.add_parser("calibrate", help="measure the stage -> image calibration on a grid",
                         description="Step the stage over a grid around the protocol's start (or --center), "
                                     "track the marks, fit the 2x3 affine stage -> image map, write it as JSON.")
    cal.add_argument("protocol", help="protocol whose capture settings (size, marks) to use")
    cal.add_argument("--stage", default="sim", help="as for rig run (default: sim)")
    cal.add_argument("--camera", default="sim", help="as for rig run (default: sim)")
    cal.add_argument("--center", "--centre", dest="center", help="X,Y grid centre in um (default: the protocol's "
                                                                "start)")
    cal.add_argument("--span", type=float, default=20.0, help="grid width in um (default 20)")
    cal.add_argument("--grid", type=int, default=3, help="points per side (default 3)")
    cal.add_argument("-o", "--out", default="calibration.json", help="file to write (default calibration.json)")
    cal.add_argument("--realtime", action="store_true", help="pace a simulated rig in real time")
    cal.add_argument("--quiet", action="store_true", help="no file notices (for scripts)")
    add_overwrite_option(cal)
    cal.add_argument("--seed", type=int, default=0)
    cal.set_defaults(func=cmd_calibrate)

    sim = sub.add_parser("sim", help="start a wire-level simulated controller (pi or ur)",
                         description="rig sim pi [--tcp PORT] | rig sim ur [--host 127.0.0.1]; pass --help after "
                                     "the device for its options.")
    sim.add_argument("device", choices=["pi", "ur"])
    sim.add_argument("rest", nargs=argparse.REMAINDER, help="options of the simulator")
    sim.set_defaults(func=cmd_sim)
