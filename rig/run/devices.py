"""What is attached to this computer, and the --stage/--camera spec to use each: serial ports
(PI controllers named by their USB vendor id), OpenCV camera indices that open, Basler pylon
cameras. A spec naming a serial port or a camera index that does not exist is refused here, before
anything is opened, with the list of what does (exit 2)."""
from __future__ import annotations

from dataclasses import dataclass

from ground.errors import BadInput

PI_USB_VENDOR = 0x1A72  # Physik Instrumente (PI) GmbH & Co. KG
OPENCV_PROBE = 8  # camera indices tried by `rig devices` (each open costs a moment)


class NoSuchDevice(BadInput):
    """A spec names a port or camera that is not there; the message lists what is."""


@dataclass(frozen=True)
class Device:
    """One thing found: its kind, the spec to give rig, and what it says about itself."""

    kind: str  # "serial", "opencv" or "pylon"
    spec: str  # e.g. "pi:/dev/ttyUSB0", "opencv:0"
    description: str


def serial_ports() -> list[Device]:
    """Every serial port pyserial sees, PI's USB controllers named as such."""
    from serial.tools import list_ports

    found = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        maker = "PI controller" if port.vid == PI_USB_VENDOR else (port.manufacturer or "")
        ids = f"USB {port.vid:04x}:{port.pid:04x}" if port.vid is not None else ""
        words = [w for w in (maker, port.description if port.description != "n/a" else "", ids) if w]
        found.append(Device("serial", f"pi:{port.device}", ", ".join(words) or "serial port"))
    return found


def opencv_cameras(indices: range = range(OPENCV_PROBE)) -> list[Device]:
    """The OpenCV camera indices that open and give a frame size."""
    import cv2

    found = []
    for index in indices:
        capture = cv2.VideoCapture(index)
        try:
            if capture.isOpened():
                w, h = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
                found.append(Device("opencv", f"opencv:{index}", f"{w}x{h}" if w and h else "opens"))
        finally:
            capture.release()
    return found


def pylon_cameras() -> list[Device]:
    """Basler cameras pylon enumerates ([] without pypylon or its runtime)."""
    try:
        from pypylon import pylon

        devices = pylon.TlFactory.GetInstance().EnumerateDevices()
    except Exception:  # noqa: BLE001 - no pylon runtime is "no pylon cameras", not a failure
        return []
    return [Device("pylon", f"pylon:{d.GetSerialNumber()}", f"{d.GetModelName()} ({d.GetDeviceClass()})")
            for d in devices]


def listing(devices: list[Device], kind: str) -> str:
    """'found: pi:/dev/ttyUSB0 (PI controller, ...), ...' or 'none found'."""
    shown = [f"{d.spec} ({d.description})" for d in devices if d.kind == kind]
    return ("found: " + ", ".join(shown)) if shown else "none found"


def check_specs(stage_spec: str, camera_spec: str) -> None:
    """Refuse a `pi:/dev/...` port or an `opencv:N` index that is not there, listing what is."""
    import os

    scheme, _, target = stage_spec.partition(":")
    target = target.split("?")[0]
    if scheme == "pi" and target.startswith("/dev/") and not os.path.exists(target):
        raise NoSuchDevice(f"--stage {stage_spec}: no serial port {target}; {listing(serial_ports(), 'serial')} "
                           "(rig devices lists what is attached)")
    scheme, _, target = camera_spec.partition(":")
    target = target.split("?")[0]
    if scheme == "opencv" and target.isdigit() and not opencv_cameras(range(int(target), int(target) + 1)):
        raise NoSuchDevice(f"--camera {camera_spec}: camera {target} does not open; "
                           f"{listing(opencv_cameras(), 'opencv')} (rig devices lists what is attached)")
