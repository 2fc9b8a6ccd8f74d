"""`rig runs DIR` (the catalogue) and `rig export LOG...` (tables to CSV or Parquet, frames to OME-TIFF,
MP4 or GIF)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from rig.cli.common import EXIT_OK, BadInput, add_speed_option, deferred, speed_of
from rig.cli.outputs import add_overwrite_option

WHERE_HELP = ("only runs whose field, parameter or user metadata KEY is VALUE (repeatable, all must hold; "
              "V1|V2 for either; e.g. --where sample=tip-3 --where speed_um_s=4)")
SINCE_HELP = "only runs started at or after this local date or time (2026-12-01, 2026-12-01T14:00)"


def add_filter_options(p) -> None:
    """--where/--since/--until, for `rig runs` and the offline commands over folders."""
    p.add_argument("--where", action="append", metavar="KEY=VALUE", help=WHERE_HELP)
    p.add_argument("--since", metavar="DATE", help=SINCE_HELP)
    p.add_argument("--until", metavar="DATE", help="only runs started before this local date or time")


def _cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:g}" if isinstance(value, float) else str(value)


def entry_json(entry, folder: Path) -> dict:
    """One catalogue entry for --json: its fields, the path joined to the folder, the date as ISO."""
    from dataclasses import asdict

    return {**asdict(entry), "path": str(folder / entry.path),
            "date": entry.started.isoformat(timespec="seconds") if entry.started else None}


def cmd_runs(args) -> int:
    """Refresh the folder's index, filter, sort, print a table (or JSON)."""
    from rig.core.jsonable import dumps
    from rig.log.text import printable
    from rig.offline.catalogue import Catalogue, select
    from rig.report.tables import format_table

    if (args.csv or args.plot) and not args.summary:
        raise BadInput("--csv and --plot are of the summary: add --summary")
    if args.summary:
        from rig.cli.summary import cmd_runs_summary

        return cmd_runs_summary(args)
    folder = Path(args.folder)
    with Catalogue(folder) as catalogue:
        stats = catalogue.refresh()
        chosen = select(catalogue.entries(), args.where, args.since, args.until, args.sort)
    for note in catalogue.notes:
        print(f"rig runs: {printable(note)}", file=sys.stderr)
    if args.json:
        print(dumps({"folder": str(folder), "runs": [entry_json(e, folder) for e in chosen]}))
        return EXIT_OK
    table = [["date", "log", "protocol", "params", "user", "outcome", "verdict", "RMSE", "status"]]
    for e in chosen:
        row = [e.started.strftime("%Y-%m-%d %H:%M:%S") if e.started else "-", e.path, e.protocol or "-",
               " ".join(f"{k}={_cell(v)}" for k, v in e.shown_params().items()) or "-",
               " ".join(f"{k}={v}" for k, v in e.user.items()) or "-", e.outcome or "-", e.verdict or "-",
               " ".join(f"{p} {v:.4g}" + (f" +- {e.uncertainty[p]:.2g}" if p in e.uncertainty else "")
                        for p, v in e.rmse.items()) or "-", e.status]
        table.append([printable(cell) for cell in row])  # every cell came from a log: escaped
    print(format_table(table, left=len(table[0])))
    for e in chosen:
        if e.status != "ok" and e.note:
            print(printable(f"{e.path}: {e.status}: {e.note}"))
    if not args.quiet:
        print(f"{len(chosen)} run(s) listed; index: {stats.read} read, {stats.reused} unchanged, "
              f"{stats.dropped} dropped", file=sys.stderr)
    return EXIT_OK


ONE_FILE = {"ome-tiff": ".ome.tif", "mp4": ".mp4", "gif": ".gif"}
VIDEOS = ("mp4", "gif")


def cmd_export(args) -> int:
    """Every log's tables into -o (a subfolder per log when there are several), every file
    checked as an output before the first is written."""
    from rig.api.export import export_files, export_run
    from rig.api.run import Run
    from rig.cli.outputs import Output, check_outputs
    from rig.log.text import printable
    from rig.offline.batch import expand_logs

    logs = expand_logs(args.log)
    out = Path(args.out)
    single = len(logs) == 1 and not args.per_log
    folders = [out] if single else [out / name for name in log_folder_names(logs)]
    for folder in folders:
        if folder.is_symlink():
            raise BadInput(f"-o {out}: {folder} is a symbolic link; an export folder is never written through one")
    suffix = ONE_FILE.get(args.format)  # a format of one file per log: DIR/<log><suffix>
    if args.speed is not None and args.format not in VIDEOS:
        raise BadInput(f"--speed is the pace of a video: --format {' or '.join(VIDEOS)}")
    speed = speed_of(args)
    stacks = [folder / f"{path.stem}{suffix}" for path, folder in zip(logs, folders)]
    files = [[stack] for stack in stacks] if suffix else [export_files(folder, args.format) for folder in folders]
    outputs = [Output("-o", path, make_folder=True) for paths in files for path in paths]
    check_outputs(outputs, [("log", p) for p in logs], args.overwrite)
    for path, folder, stack in zip(logs, folders, stacks):
        run = Run(path)
        if args.format == "ome-tiff":
            from rig.api.stack_export import export_ome_tiff

            folder.mkdir(parents=True, exist_ok=True)
            export_ome_tiff(run, stack, args.overwrite)
            done = f"frames -> {printable(stack)}"
        elif args.format in VIDEOS:
            from rig.api.video_export import export_video

            folder.mkdir(parents=True, exist_ok=True)
            info = export_video(run, stack, args.format, speed, args.overwrite)
            done = (f"{info.frames} of {info.logged_frames} frames, {info.duration_s:.2f} s at x{speed:g}, "
                    f"{info.width}x{info.height} -> {printable(stack)}")
        else:
            written = export_run(run, folder, args.format, args.overwrite)
            done = f"{len(written) - 1} tables -> {printable(folder)}"
        if not args.quiet:
            print(f"{printable(path)}: {done}", file=sys.stderr)
        for note in run.notes:
            print(f"{printable(path.name)}: note: {printable(note)}", file=sys.stderr)
    return EXIT_OK


def log_folder_names(logs: list[Path]) -> list[str]:
    """One folder name per log that no other log's can equal: the stem; the path from the logs'
    common folder where stems repeat (a/x/r.mcap, b/x/r.mcap: a_x_r, b_x_r); a -2, -3 ... after
    any name still taken (a_x/r and a/x_r)."""
    from rig.core.files import safe_name

    stems = [p.stem for p in logs]
    if len(set(stems)) != len(stems):
        resolved = [p.resolve() for p in logs]
        common = Path(os.path.commonpath([str(p.parent) for p in resolved]))
        stems = ["_".join(p.with_suffix("").relative_to(common).parts) for p in resolved]
    names: list[str] = []
    for stem in stems:
        name, n = safe_name(stem), 1
        while name in names:
            n += 1
            name = f"{safe_name(stem)}-{n}"
        names.append(name)
    return names


def add_commands(sub) -> None:
    """runs and export."""
    r = sub.add_parser("runs", help="list the runs under a folder (an index beside them, kept up to date)",
                       description="The runs under FOLDER with their date, protocol, parameters, user metadata, "
                                   "outcome, verdict and RMSE per parameter. An index (FOLDER/.rig-index.sqlite) "
                                   "remembers what each log said; new or changed logs are read again, so the logs "
                                   "stay the truth. A damaged or unreadable log is listed as such.")
    r.add_argument("folder", help="folder of MCAP logs (searched recursively)")
    add_filter_options(r)
    r.add_argument("--sort", metavar="KEY", help="sort by a field or parameter (date, protocol, speed_um_s, "
                                                 "rmse.b1, ...); --sort=-KEY for descending (default date)")
    r.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    r.add_argument("--summary", action="store_true",
                   help="the runs grouped by the varied parameters: RMSE (mean +- spread over repeats), lag, "
                        "verdicts per group")
    r.add_argument("--csv", metavar="FILE.csv", help="with --summary: the groups as CSV")
    r.add_argument("--plot", metavar="FILE.png", help="with --summary: RMSE against each varied parameter")
    r.add_argument("--quiet", action="store_true", help="no index summary on stderr")
    r.set_defaults(func=deferred("rig.cli.catalogue", "cmd_runs"))

    e = sub.add_parser("export", help="write a log's tables as CSV or Parquet, its frames as OME-TIFF, MP4 or GIF",
                       description="One table per topic family (estimates with expected, error and flags; "
                                   "expected; features; commands; actual; events), units in the column names, "
                                   "t_s from the profile start and wall_time_ns (Unix) in every table, and "
                                   "run.json with the metadata and the time base.")
    e.add_argument("log", nargs="+", help="MCAP logs or folders of them")
    e.add_argument("--format", choices=("csv", "parquet", *ONE_FILE), default="csv",
                   help="file format (default csv; parquet needs pyarrow); ome-tiff: the frames as "
                        "DIR/<log>.ome.tif with per-frame DeltaT and the calibration's pixel size (rig[formats]); "
                        "mp4, gif: DIR/<log>.mp4|.gif, the frames with the tracked and expected marks, the "
                        "velocity arrows and the estimated vs expected curves beside them, at the log's pace "
                        "(rig[formats])")
    e.add_argument("-o", "--out", required=True, metavar="DIR",
                   help="folder to write (one log: its tables; several: a subfolder per log)")
    e.add_argument("--per-log", action="store_true", help="a subfolder per log even for one log")
    e.add_argument("--quiet", action="store_true", help="no file notices")
    add_speed_option(e, "with --format mp4|gif: the video's")
    add_overwrite_option(e)
    e.set_defaults(func=deferred("rig.cli.catalogue", "cmd_export"))

