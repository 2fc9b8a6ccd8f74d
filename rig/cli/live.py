"""The live view's command line: `--live`/`--live-fps` for `rig run`, and `rig play`.

Light on purpose: nothing here imports foxglove or the log machinery until a command runs, so the
parser stays as fast as the rest of rig's.
"""
from __future__ import annotations

import sys

from ground.errors import BadInput
from rig.cli.common import EXIT_INTERRUPTED, EXIT_OK, add_speed_option, speed_of
from rig.live.address import DEFAULT_HOST, DEFAULT_PORT

LIVE_HELP = (f"serve the run live over the Foxglove WebSocket protocol (bare --live: {DEFAULT_HOST}:{DEFAULT_PORT}; "
             "other than loopback only when a HOST is named; port 0: any free port)")
FPS_HELP = "images per second of wall time sent live (default 30; 0: every frame); the log keeps every frame"


def add_live_options(parser, *, required_default: bool = False) -> None:
    """--live [HOST:]PORT and --live-fps N on a command's parser."""
    parser.add_argument("--live", nargs="?", const="", default="" if required_default else None,
                        metavar="[HOST:]PORT", help=LIVE_HELP)
    parser.add_argument("--live-fps", type=float, default=30.0, metavar="N", help=FPS_HELP)


def start_live(args, name: str = "rig"):
    """The LivePublisher asked for by --live (None without it), its server already listening, so
    a port in use or an address not of this machine fails here (ValueError: exit 2) before
    anything moves. Prints the URL to stderr."""
    if getattr(args, "live", None) is None:
        return None
    from rig.live.address import parse_address

    host, port = parse_address(args.live)
    if not args.live_fps >= 0:
        raise BadInput(f"--live-fps must be >= 0, got {args.live_fps}")
    from rig.live.publisher import LivePublisher
    from rig.live.server import LiveServer

    server = LiveServer(host, port, name=name)
    print(f"live: {server.url} (Foxglove: open connection, Foxglove WebSocket; layout "
          "docs/foxglove/rig-layout.json, in Lichtblick rig-layout-lichtblick.json)", file=sys.stderr, flush=True)
    return LivePublisher(server, max_image_rate=args.live_fps)


def add_play_command(sub) -> None:
    p = sub.add_parser("play", help="replay a log to a live Foxglove WebSocket server",
                       description="Replay LOG (a rig run, or a foreign log with images) to a Foxglove "
                                   "WebSocket server as it happened: the same topics as a live run, with "
                                   "the overlay and /rig/quality computed from the logged messages.")
    p.add_argument("log", help="MCAP log (a rig run, or a foreign log with images)")
    add_speed_option(p, "playback")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--image-topic", help="image topic (default: the log's only image topic)")
    add_live_options(p, required_default=True)
    p.set_defaults(func=cmd_play)


def cmd_play(args) -> int:
    from rig.live.play import replay, scene_of
    from rig.log.reader import LogError
    from rig.log.recordings import open_log

    speed = speed_of(args)
    with open_log(args.log) as reader:
        reader.summary()  # not MCAP, or unreadable: LogError (exit 2) before the server starts
        publisher = start_live(args, name=f"rig play {reader.path.name}")
        publisher.use_scene(scene_of(reader))
        try:
            passes = 0
            while True:
                count = replay(reader, publisher, speed, args.image_topic)
                passes += 1
                if not args.loop or count == 0:
                    break
                publisher.reset()
        except KeyboardInterrupt:
            publisher.close()
            print("rig: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except LogError:
            publisher.close()
            raise
        publisher.close()
        for line in reader.losses:
            print(f"note: {line}", file=sys.stderr)
    print(f"played {args.log}: {count} messages{f', {passes} passes' if passes > 1 else ''}", file=sys.stderr)
    return EXIT_OK

