"""drivers.registry as a table: each driver parses its own spec, unknown options are refused by
the driver, the --stage/--camera help comes from the rows, and a new stage driver is one module
plus one row."""
from __future__ import annotations

import numpy as np
import pytest

from drivers import registry
from drivers.clock import VirtualClock
from drivers.interfaces import Stage
from drivers.registry import SceneView, SpecError, camera_help, is_simulated, open_camera, open_stage, stage_help
from rig.cli.main import main

THROWAWAY = '''
"""A throwaway stage driver: a simulated NanoCube under another scheme, with an option of its own."""
from drivers.sim.stage import PRESETS, SimStage
from drivers.spec import SpecOptions


class BenchStage(SimStage):
    @classmethod
    def from_spec(cls, target, options, clock, *, seed=0, **_):
        read = SpecOptions(options, f"bench:{target}")
        noise = read.number("noise", 0.0)
        read.done()
        stage = cls(clock, PRESETS["nanocube"], seed=seed, model=f"bench {target}")
        stage.noise = noise
        return stage
'''


@pytest.fixture
def bench(tmp_path, monkeypatch):
    """The throwaway driver: one module on the path, one row in the table, nothing else."""
    (tmp_path / "bench_stage_driver.py").write_text(THROWAWAY)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(registry.STAGES, "bench",
                        registry.Entry("bench_stage_driver", "BenchStage", "bench:NAME[?noise=M]", {"simulated": True}))


def test_a_new_stage_driver_is_one_module_and_one_row(bench, capsys):
    clock = VirtualClock()
    stage = open_stage("bench:left?noise=1e-9", clock, seed=3)
    assert isinstance(stage, Stage) and type(stage).__name__ == "BenchStage"
    assert stage.model == "bench left" and stage.noise == 1e-9
    stage.connect()
    stage.move_to([20e-6, 50e-6, 50e-6])
    assert stage.actual().pose[:3] == pytest.approx((20e-6, 50e-6, 50e-6), abs=1e-8)
    stage.close()
    assert is_simulated("bench:left")
    assert "bench:NAME[?noise=M]" in stage_help()
    with pytest.raises(SystemExit) as help_exit:
        main(["run", "--help"])
    assert help_exit.value.code == 0
    run_help = capsys.readouterr().out
    assert "bench:NAME[?noise=M]" in " ".join(run_help.split())
    with pytest.raises(SpecError, match=r"bench:left: unknown option\(s\) speed \(known: noise\)"):
        open_stage("bench:left?speed=2", clock)


def test_unknown_scheme_names_the_table():
    with pytest.raises(SpecError, match=r"--stage 'warp:9': unknown driver 'warp' \(known: sim, pi, ur\)"):
        open_stage("warp:9", VirtualClock())
    with pytest.raises(SpecError, match=r"unknown driver 'usb' \(known: sim, opencv, pylon\)"):
        open_camera("usb:0", VirtualClock(), None, None)


@pytest.mark.parametrize("spec, message", [
    ("sim?speed=1", r"sim:nanocube: unknown option\(s\) speed \(known: none\)"),
    ("sim:moon", r"unknown simulated stage 'moon' \(known: nanocube, ur\)"),
    ("pi:/dev/null?baud=9600&mdoe=wave", r"pi:/dev/null: unknown option\(s\) mdoe \(known: baud, rate, mode\)"),
    ("pi:/dev/null?mode=burst", r"option mode must be stream or wave, not 'burst'"),
    ("pi:/dev/null?rate=fast", r"option rate='fast' is not a number"),
    ("pi:/dev/null?rate=0", r"option rate=0 must be > 0"),
    ("pi:/dev/null?baud=9600.5", r"option baud=9600.5 is not a whole number"),
    ("pi", r"give a port"),
    ("ur:127.0.0.1?frequncy=125", r"ur:127.0.0.1: unknown option\(s\) frequncy \(known: frequency, trigger_out, mode\)"),
    ("ur:127.0.0.1?trigger_out=8", r"ur:127.0.0.1: trigger_out=8 is not a standard digital output \(0..7\)"),
    ("ur:127.0.0.1?frequency=nan", r"not a finite number"),
    ("ur", r"give the robot's address"),
])
def test_stage_drivers_refuse_bad_specs_before_connecting(spec, message):
    with pytest.raises(SpecError, match=message):
        open_stage(spec, VirtualClock())


VIEW = SceneView(np.array([[2e6, 0, 0], [0, 2e6, 0]]), (0.0, 0.0), np.zeros((1, 2)), 64, 48, 30.0)


@pytest.mark.parametrize("spec, message", [
    ("sim?drop=0.1&blur=2", r"sim camera: unknown option\(s\) blur \(known: drop, jitter, noise, stall, stall_at, trigger\)"),
    ("sim:left", r"takes no target"),
    ("opencv:0?fps=30", r"opencv:0: unknown option\(s\) fps"),
    ("opencv", r"give a device index"),
])
def test_camera_drivers_refuse_bad_specs(spec, message):
    clock = VirtualClock()
    stage = open_stage("sim", clock)
    with pytest.raises(SpecError, match=message):
        open_camera(spec, clock, stage, VIEW)


def test_sim_camera_from_its_spec_images_the_stage():
    clock = VirtualClock()
    stage = open_stage("sim", clock)
    stage.connect()
    camera = open_camera("sim?noise=0&drop=0", clock, stage, VIEW, seed=1)
    camera.open()
    frame = camera.grab()
    assert frame.image.shape == (48, 64) and camera.settings.noise_sigma == 0.0


def test_help_lists_every_row_and_simulation_is_per_row():
    assert all(row.help in stage_help() for row in registry.STAGES.values())
    assert all(row.help in camera_help() for row in registry.CAMERAS.values())
    assert is_simulated("sim:ur") and is_simulated("sim?drop=0.1")
    assert not any(is_simulated(s) for s in ("pi:/dev/ttyUSB0", "ur:1.2.3.4", "opencv:0", "pylon", "warp"))
