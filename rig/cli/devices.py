"""`rig devices`: what is attached (serial ports, OpenCV cameras, pylon cameras) and the spec of each."""
from __future__ import annotations

from rig.cli.common import EXIT_OK


def cmd_devices(args) -> int:
    from rig.core.jsonable import dumps
    from rig.report.tables import format_table
    from rig.run.devices import opencv_cameras, pylon_cameras, serial_ports

    found = serial_ports() + opencv_cameras() + pylon_cameras()
    if args.json:
        print(dumps({"devices": [{"kind": d.kind, "spec": d.spec, "description": d.description} for d in found]}))
        return EXIT_OK
    rows = [["kind", "spec", "description"]] + [[d.kind, d.spec, d.description] for d in found]
    print(format_table(rows, left=3) if found else "no serial ports, OpenCV cameras or pylon cameras found")
    print("use a spec as --stage SPEC / --camera SPEC (pi:PORT is a PI controller on that port); "
          "without hardware: --stage sim --camera sim")
    return EXIT_OK


def add_commands(sub) -> None:
    from rig.cli.common import deferred

    d = sub.add_parser("devices", help="list serial ports and cameras, with the --stage/--camera spec of each",
                       description="Serial ports (pyserial; PI's USB controllers named), the OpenCV camera "
                                   "indices that open and the Basler pylon cameras, each with the spec to give "
                                   "--stage or --camera.")
    d.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    d.set_defaults(func=deferred("rig.cli.devices", "cmd_devices"))
