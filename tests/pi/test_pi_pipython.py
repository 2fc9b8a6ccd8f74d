"""PI's own PIPython client against the simulator: an independent check of the wire protocol.

PIPython is proprietary (PI EULA) and never a dependency: this test runs only where it is
importable (e.g. `pip install --target DIR pipython pyusb --ignore-requires-python`, then
PYTHONPATH=DIR), and is skipped otherwise.
"""
from __future__ import annotations

import time

import pytest

pipython = pytest.importorskip("pipython")
from pipython.pidevice.interfaces.piserial import PISerial  # noqa: E402


def test_pipython_drives_the_simulator(sim):
    """One test, one GCSDevice: PIPython keeps connection callbacks per class, so a second device in
    the same process would be called back through the first one's closed port."""
    device = pipython.GCSDevice(gateway=PISerial(port=sim.pty, baudrate=115200))
    try:
        _motion_and_errors(device)
        _data_recorder(device)
    finally:
        device.close()


def _motion_and_errors(device):
    assert "E-727" in device.qIDN()
    assert device.qSAI() == ["1", "2", "3"]
    assert device.qCSV() == 2.0
    device.SVO(["1", "2", "3"], [True, True, True])
    assert device.qSVO() == {"1": True, "2": True, "3": True}
    assert device.qTMX("1") == {"1": 100.0}
    device.VEL("1", 500.0)
    device.MOV(["1", "2"], [12.5, 7.0])
    assert device.qMOV(["1", "2"]) == {"1": 12.5, "2": 7.0}
    assert device.IsMoving("1")["1"]
    deadline = time.monotonic() + 2
    while not all(device.qONT().values()):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    pos = device.qPOS()
    assert pos["1"] == pytest.approx(12.5, abs=0.01) and pos["2"] == pytest.approx(7.0, abs=0.01)
    assert device.IsControllerReady()
    with pytest.raises(pipython.GCSError) as info:
        device.MOV("1", 150.0)  # PIPython checks ERR? itself
    assert info.value.val == 7


def _data_recorder(device):
    device.DRC(1, "1", 2)
    device.RTR(20)
    device.DRT(0, 4, 0)
    device.MOV("1", 5.0)
    time.sleep(0.2)
    header = device.qDRR([1], 1, 100)
    deadline = time.monotonic() + 2
    while device.bufstate is not True:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    data = device.bufdata
    assert int(header["NDATA"]) == 100 and len(data[0]) == 100
    assert data[0][0] == pytest.approx(12.5, abs=0.01) and data[0][0] > data[0][-1] >= 5.0 - 1e-6
