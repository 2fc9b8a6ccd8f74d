"""`rig calibrate`'s session: open the rig a protocol names, measure the calibration over a grid
around its start pose, and stop and close the stage however the measurement ends."""
from __future__ import annotations

from rig.core.estimator_config import EstimatorConfig, build_extractor
from rig.run.calibrate import CalibrationResult, grid, measure
from rig.run.experiment import open_rig
from rig.run.protocol import LoadedProtocol, as_start_pose, marker_offsets


def calibrate_protocol(loaded: LoadedProtocol, *, stage: str, camera: str, realtime: bool, seed: int,
                       span: float, points: int, centre_xy: tuple[float, float] | None = None
                       ) -> tuple[CalibrationResult, dict]:
    """The calibration measured on a points x points grid `span` m wide, centred on the protocol's
    start pose (or on centre_xy, m), with the protocol's capture and tracker. Returns the result
    and the hardware's description (stage, camera) to save with it."""
    capture = loaded.protocol.capture
    markers = marker_offsets(capture)
    centre = as_start_pose(loaded.protocol.start)
    if centre_xy is not None:
        centre[:2] = centre_xy
    poses = grid(centre, span, points)
    clock, stage_driver, camera_driver = open_rig(stage, camera, capture, realtime, seed)
    principal_point = ((capture.width - 1) / 2.0, (capture.height - 1) / 2.0)
    extractor = build_extractor(EstimatorConfig("", "", {}, dict(capture.features)), len(markers), principal_point)
    stage_driver.connect()
    try:
        result = measure(stage_driver, camera_driver, clock, extractor, poses, markers, principal_point)
    finally:
        stage_driver.stop()
        stage_driver.close()
    return result, {"stage": stage_driver.describe(), "camera": camera_driver.describe()}
