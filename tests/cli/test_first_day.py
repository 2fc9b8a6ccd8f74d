"""First-day mistakes: each gets a message that points to the fix, and exit 2."""
from __future__ import annotations

import pytest

from rig.cli.main import main

PROTOCOL = "protocols/nanocube_translation_x.py"


@pytest.mark.parametrize("typo, fix", [("--real-time", "--realtime"), ("--over-write", "--overwrite")])
def test_a_mistyped_option_gets_the_close_match(typo, fix, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", PROTOCOL, typo])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert f"unrecognized arguments: {typo}; did you mean {fix}?" in err


def test_two_mistyped_options_get_each_its_match(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", PROTOCOL, "--real-time", "--over-write"])
    assert stop.value.code == 2
    assert "did you mean --realtime (for --real-time), --overwrite (for --over-write)?" in capsys.readouterr().err


def test_an_option_far_from_any_gets_no_guess(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", PROTOCOL, "--zzzzqqq"])
    assert stop.value.code == 2 and "did you mean" not in capsys.readouterr().err


def test_a_serial_port_that_is_not_there_is_exit_2_listing_the_ports(capsys):
    from rig.run.devices import serial_ports

    code = main(["run", PROTOCOL, "--stage", "pi:/dev/ttyUSB9", "--camera", "sim", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--stage pi:/dev/ttyUSB9: no serial port /dev/ttyUSB9" in err
    ports = serial_ports()
    assert all(p.spec in err for p in ports) and ("none found" in err) == (not ports)
    assert "rig devices" in err


def test_a_camera_index_that_does_not_open_is_exit_2_listing_the_cameras(capsys):
    from rig.run.devices import opencv_cameras

    code = main(["run", PROTOCOL, "--camera", "opencv:5", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--camera opencv:5: camera 5 does not open" in err
    cameras = opencv_cameras()
    assert all(c.spec in err for c in cameras) and ("none found" in err) == (not cameras)


def test_rig_devices_lists_what_pyserial_and_opencv_find(capsys):
    import json

    from serial.tools import list_ports

    assert main(["devices", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["devices"]
    assert {d["spec"] for d in listed if d["kind"] == "serial"} == {f"pi:{p.device}" for p in list_ports.comports()}
    assert main(["devices"]) == 0
    assert "--stage sim --camera sim" in capsys.readouterr().out


def test_pi_usb_vendor_id_names_the_controller(monkeypatch):
    from serial.tools import list_ports_common

    from rig.run import devices

    port = list_ports_common.ListPortInfo("/dev/ttyUSB0")
    port.vid, port.pid, port.description = devices.PI_USB_VENDOR, 0x1008, "C-884"
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: [port])
    [found] = devices.serial_ports()
    assert found.spec == "pi:/dev/ttyUSB0" and found.description.startswith("PI controller, C-884, USB 1a72:1008")


def test_a_mistyped_setting_names_its_match_and_only_its_owners_settings(tmp_path, capsys):
    from tests.helpers.api_logs import synthetic_log

    from estimator.registry import list_settings
    from estimator.trackers.registry import list_settings as tracker_settings

    import re

    log = synthetic_log(tmp_path / "one.mcap")
    assert main(["analyze", str(log), "--set", "zzzz=1", "--quiet"]) == 2  # nothing close: both, labelled
    err = capsys.readouterr().err
    assert "unknown setting 'zzzz' (estimator smo: " in err
    tracker = re.search(r"; tracker (\w+): ", err).group(1)
    assert all(name in err for name in tracker_settings(tracker))
    assert main(["analyze", str(log), "--set", "tau_pp=0.05", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown setting 'tau_pp': did you mean 'tau_p'? (the estimator smo's settings: " in err
    assert all(name in err for name in list_settings("smo"))
    listed = set(err.split("settings: ")[1].rstrip(")\n").split(", "))
    assert not listed & (set(tracker_settings(tracker)) - set(list_settings("smo")))  # no tracker names
