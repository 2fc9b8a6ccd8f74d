"""rig export --format mp4|gif, read back with PyAV's decoder (not rig's writer): one frame per logged
frame (or the speed-scaled count), the log's pace in the presentation times, the frame and the
curves beside it, a tracked mark drawn where the log says it was; and the refusals."""
from __future__ import annotations

import numpy as np
import pytest

import rig
from rig.cli.main import main

av = pytest.importorskip("av")

GREEN = np.array([26, 230, 51])  # the tracked mark's colour (rig.live.overlay's TRACKED)


def _decode(path):
    with av.open(str(path)) as container:
        return [(frame.time, frame.to_ndarray(format="rgb24")) for frame in container.decode(video=0)]


def _logged(path):
    """The logged frames (t_s, seq, image) and the tracked points as pixel (col, row) by seq."""
    run = rig.open(path)
    frames = [(f.t_s, f.seq, f.image) for f in run.frames()]
    features = run.features.to_pandas()
    xy = features[["p0_x_px", "p0_y_px"]].to_numpy()
    pixels = run.calibration.to_pixels(xy)  # image plane (y up, origin at the principal point) -> col, row
    return frames, dict(zip(features["seq"].tolist(), pixels))


def _ring_is_green(image, centre, radius=6.0):
    """Most of the circle of this radius about centre is the tracked mark's green (codec blur allowed)."""
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    cols = np.round(centre[0] + radius * np.cos(angles)).astype(int)
    rows = np.round(centre[1] + radius * np.sin(angles)).astype(int)
    inside = (cols >= 0) & (cols < image.shape[1]) & (rows >= 0) & (rows < image.shape[0])
    pixels = image[rows[inside], cols[inside]].astype(int)
    green = (np.abs(pixels - GREEN).max(axis=1) < 70) & (pixels[:, 1] > pixels[:, 0] + 80)
    return inside.sum() >= 12 and green.mean() > 0.5


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_video_reads_back_with_every_frame_at_the_logs_pace(speed_run, tmp_path, fmt):
    path, _ = speed_run
    assert main(["export", str(path), "--format", fmt, "-o", str(tmp_path), "--quiet"]) == 0
    decoded = _decode(tmp_path / f"{path.stem}.{fmt}")
    frames, tracked = _logged(path)
    assert len(decoded) == len(frames)
    height, width = frames[0][2].shape[:2]
    image = decoded[0][1]
    assert image.shape[0] == height and image.shape[1] > width * 1.8  # the frame, the curves at its right
    period = float(np.median(np.diff([t for t, _, _ in frames])))
    shown = np.array([t for t, _ in decoded])
    logged = np.array([t for t, _, _ in frames]) - frames[0][0]
    assert np.abs(shown - logged).max() < period  # the pace within one frame
    region = np.array([d[1][:height, :width].astype(int) for d in decoded[::10]])
    truth = np.array([f[2].astype(int) for f in frames[::10]])
    assert np.median(np.abs(region - truth[..., None])) <= 4  # the logged frame, unscaled, under the marks
    hits = [k for k, ((_, image), (_, seq, _)) in enumerate(zip(decoded, frames))
            if seq in tracked and np.isfinite(tracked[seq]).all() and _ring_is_green(image, tracked[seq])]
    assert len(hits) > 0.8 * len(frames)  # the mark where rig tracked it, in nearly every frame
    far = tracked[frames[hits[0]][1]] + np.array([40.0, 40.0])  # and not 40 px away
    assert not _ring_is_green(decoded[hits[0]][1], far)


def _kept(times, speed, tick, gap):
    """The frames a video shows at this speed: each one at least `gap` ticks after the last shown."""
    kept, last = [], None
    for t in times:
        pts = round((t - times[0]) / speed / tick)
        if last is None or pts - last >= gap:
            kept.append(pts * tick)
            last = pts
    return kept


@pytest.mark.parametrize("fmt, speed", [("mp4", 0.5), ("gif", 4.0)])
def test_speed_scales_the_times_and_the_frame_count(speed_run, tmp_path, fmt, speed):
    path, _ = speed_run
    assert main(["export", str(path), "--format", fmt, "--speed", str(speed), "-o", str(tmp_path),
                 "--quiet"]) == 0
    decoded = _decode(tmp_path / f"{path.stem}.{fmt}")
    times = [t for t, _, _ in _logged(path)[0]]
    want = _kept(times, speed, 1 / 90000 if fmt == "mp4" else 0.01, 750 if fmt == "mp4" else 2)
    if fmt == "gif":
        assert len(want) < len(times) / 2  # 30 frames/s at x4: faster than a GIF shows, frames left out
    assert len(decoded) == len(want)
    period = float(np.median(np.diff(times))) / speed
    assert np.abs(np.array([t for t, _ in decoded]) - np.array(want)).max() < max(period, 0.01)
    assert decoded[-1][0] == pytest.approx((times[-1] - times[0]) / speed, abs=max(period, 0.02))


def test_an_existing_video_or_a_symlink_is_refused(speed_run, tmp_path, capsys):
    path, _ = speed_run
    target = tmp_path / f"{path.stem}.mp4"
    target.write_bytes(b"not mine")
    capsys.readouterr()
    assert main(["export", str(path), "--format", "mp4", "-o", str(tmp_path), "--quiet"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert target.read_bytes() == b"not mine"
    outside = tmp_path / "outside"
    outside.mkdir()
    elsewhere = outside / "precious.gif"
    elsewhere.write_bytes(b"keep")
    (tmp_path / f"{path.stem}.gif").symlink_to(elsewhere)
    assert main(["export", str(path), "--format", "gif", "-o", str(tmp_path), "--quiet", "--overwrite"]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert elsewhere.read_bytes() == b"keep"
    assert main(["export", str(path), "--format", "mp4", "-o", str(tmp_path), "--quiet", "--overwrite"]) == 0
    assert len(_decode(target)) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["outside", target.name, f"{path.stem}.gif"])


@pytest.mark.parametrize("argv, needle", [(["--format", "mp4", "--speed", "0"], "--speed"),
                                          (["--format", "gif", "--speed", "nan"], "--speed"),
                                          (["--format", "csv", "--speed", "2"], "--speed is the pace of a video")])
def test_bad_speeds_exit_2_with_one_line(speed_run, tmp_path, capsys, argv, needle):
    path, _ = speed_run
    capsys.readouterr()
    assert main(["export", str(path), *argv, "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out").exists()


def test_marks_are_drawn_image_plane_y_up_and_zoomed_about_pixel_centres():
    """A tracked point at image-plane (10, 30) px (y up) is drawn 30 rows above the principal
    point; at zoom 3 pixel (col, row) is at 3 * (col, row) + 1 (pixel centres at integers)."""
    from rig.api.video_export import _draw_marks
    from rig.core.calibration import Calibration
    from rig.live.overlay import marks, scene_for

    cal = Calibration.from_view(1e6, (0.0, 0.0), principal_point=(40.0, 50.0))
    scene = scene_for(cal, np.zeros((0, 2)), "translation")
    drawn = marks(scene, 0.0, {"points": [[10.0, 30.0]]}, None, None)
    assert drawn.tracked.tolist() == [[50.0, 20.0]]
    for zoom in (1, 3):
        image = np.zeros((100 * zoom, 100 * zoom, 3), np.uint8)
        _draw_marks(image, drawn, zoom)
        centre = np.array([50.0, 20.0]) * zoom + (zoom - 1) / 2
        assert _ring_is_green(image, centre, 6.0 * zoom)
        assert not _ring_is_green(image, np.array([50.0, 80.0]) * zoom, 6.0 * zoom)  # not y down
