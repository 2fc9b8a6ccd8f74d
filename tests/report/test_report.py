"""`rig report`: one self-contained HTML page per log, with the numbers of `rig analyze`, that a
browser renders offline (headless Chromium, screenshot checked for plots)."""
import base64
import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap_protobuf.writer import Writer

from rig.offline.analysis import AnalysisOptions, estimate, prepare
from rig.cli.main import main
from rig.offline.report_page import scored_mask
from rig.report.tables import fmt

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
RENDER_TIMEOUT_S = 30.0
SECTIONS = {"estimates", "tracks", "metrics", "errors", "stage", "frames", "segments", "events", "notes", "settings",
            "calibration", "metadata"}


class Page(HTMLParser):
    """Tags, attributes, section ids, the metrics table's cells and the text of one page."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.metrics: dict[str, list[tuple[str, str | None]]] = {}  # param -> [(text, data-value)]
        self.rows: dict[str, list[list[tuple[str, str | None]]]] = {}  # table class -> body rows of (text, data-value)
        self._any: dict | None = None
        self._table: list[str] = []
        self._row: str | None = None
        self._cell: dict | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag == "table":
            self._table.append(attrs.get("class", ""))
        in_metrics = bool(self._table) and self._table[-1] == "metrics"
        if in_metrics and tag == "th" and "data-param" in attrs:
            self._row = attrs["data-param"]
            self.metrics[self._row] = []
        if in_metrics and tag == "td" and self._row is not None:
            self._cell = {"value": attrs.get("data-value"), "text": ""}
        if tag == "tr" and self._table:
            self.rows.setdefault(self._table[-1], []).append([])
        if tag == "td" and self._table:
            self._any = {"value": attrs.get("data-value"), "text": ""}

    def handle_endtag(self, tag):
        if tag == "table" and self._table:
            self._table.pop()
        if tag == "td" and self._cell is not None:
            self.metrics[self._row].append((self._cell["text"].strip(), self._cell["value"]))
            self._cell = None
        if tag == "td" and self._any is not None:
            self.rows[self._table[-1]][-1].append((self._any["text"].strip(), self._any["value"]))
            self._any = None
        if tag == "tr":
            self._row = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell["text"] += data
        if self._any is not None:
            self._any["text"] += data

    def all(self, tag: str, cls: str | None = None) -> list[dict]:
        return [a for t, a in self.tags if t == tag and (cls is None or a.get("class") == cls)]

    def body(self, cls: str) -> list[list[tuple[str, str | None]]]:
        """The table's body rows (its header row has no td cells)."""
        return [row for row in self.rows.get(cls, []) if row]

    @property
    def ids(self) -> set[str]:
        return {a["id"] for _, a in self.tags if "id" in a}

    @property
    def plain(self) -> str:
        return " ".join(" ".join(self.text).split())


def _quiet_main(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


@pytest.fixture(scope="module")
def translation_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "translation.mcap"
    code, _ = _quiet_main(["run", str(ROOT / "protocols" / "nanocube_translation_x.py"), "--out", str(out)])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def translation_report(translation_log):
    out = translation_log.with_name("report.html")
    start = time.monotonic()
    code, stdout = _quiet_main(["report", str(translation_log), "-o", str(out)])
    seconds = time.monotonic() - start
    assert code == 0
    assert stdout.strip() == f"report: {out}"
    assert seconds < 30, seconds
    return out


def write_foreign_log(path: Path, frames: int = 50, v_px: float = 20.0, metadata: dict | None = None) -> None:
    """A log rig did not write: Foxglove PNG frames of a dark disc moving right at v_px px/s."""
    with open(path, "wb") as f, Writer(f) as w:
        if metadata:
            w.add_metadata("acquisition", metadata)
        for k in range(frames):
            t = k / 25.0
            img = np.full((120, 160), 210, np.uint8)
            cv2.circle(img, (int(round((40 + v_px * t) * 16)), 60 * 16), 5 * 16, 40, -1, cv2.LINE_AA, shift=4)
            ok, png = cv2.imencode(".png", cv2.GaussianBlur(img, (0, 0), 1.0))
            ns = int(1.7e18) + int(round(t * 1e9))
            msg = CompressedImage(data=png.tobytes(), format="png", frame_id="cam")
            msg.timestamp.FromNanoseconds(ns)
            w.write_message("/cam/compressed", msg, log_time=ns, publish_time=ns)


@pytest.fixture(scope="module")
def foreign_report(tmp_path_factory):
    folder = tmp_path_factory.mktemp("foreign")
    log = folder / "foreign.mcap"
    write_foreign_log(log, metadata={"operator": "<script>alert('x')</script> & co", "long": "y" * 5000})
    options = ["--model", "translation", "--estimator", "fdls", "--scale", "1e6", "--center", "80,60"]
    code, stdout = _quiet_main(["report", str(log), *options])
    assert code == _quiet_main(["analyze", str(log), *options, "--quiet"])[0]  # the exit code of rig analyze
    out = log.with_suffix(".html")  # default: next to the log
    assert stdout.strip() == f"report: {out}"
    return out


def _png_of(src: str) -> np.ndarray:
    head = "data:image/png;base64,"
    assert src.startswith(head), src[:60]
    image = cv2.imdecode(np.frombuffer(base64.b64decode(src[len(head):], validate=True), np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[0] > 100 and image.shape[1] > 100
    return image


def _assert_self_contained(text: str, page: Page) -> None:
    for needle in ("http://", "https://", 'src="//', "href=", "url(", "@import"):
        assert needle not in text, needle
    assert not page.all("script") and not page.all("link") and not page.all("iframe") and not page.all("a")
    for tag, attrs in page.tags:
        for name in ("src", "href", "srcset", "data", "poster", "action"):
            if name in attrs:
                assert tag == "img" and name == "src" and attrs[name].startswith("data:image/png;base64,"), (tag, name)


# ---- the page --------------------------------------------------------------------------------

def test_report_is_self_contained_html_with_every_section(translation_report, translation_log):
    text = translation_report.read_text(encoding="utf-8")
    page = Page(text)
    assert text.startswith("<!DOCTYPE html>")
    _assert_self_contained(text, page)
    assert SECTIONS <= page.ids
    images = page.all("img")
    assert len(images) >= 3  # expected vs estimated, tracks over a frame, error histogram
    for img in images:
        _png_of(img["src"])
        assert img.get("alt")
    plain = page.plain
    import rig

    assert f"rig report: {translation_log.name}" in plain
    assert str(translation_log) in plain and f"rig version {rig.__version__}" in plain and "analysed 20" in plain
    assert "smo / translation" in plain
    assert "no expected values" not in plain
    # metadata: every record of the log, long values cut with the whole folded away
    for record in ("clock", "rig", "protocol", "calibration", "capture", "estimator", "hardware", "run"):
        assert record in plain
    assert page.all("details")
    # calibration and settings
    assert "from the log" in plain and "159.5, 119.5" in plain and "0.5 um per px" in plain
    assert "tau_p 0.1" in plain and "substeps 200" in plain
    notes = plain[plain.index("Notes"):plain.index("Estimator settings")]
    assert "tracker auto chose tip" in notes  # the demo protocol images the tip; nothing was lost
    assert not any(word in notes for word in ("dropped", "stall", "lost on", "reordered")), notes


def test_report_header_says_when_how_long_and_on_what(translation_report, translation_log):
    import datetime as dt

    from rig.log.reader import LogReader

    with LogReader(translation_log) as reader:
        meta = reader.metadata()
    started = (meta["clock"]["time_offset_ns"] + meta["run"]["profile_start_s"] * 1e9) / 1e9
    when = dt.datetime.fromtimestamp(started).astimezone().isoformat(timespec="seconds")
    plain = Page(translation_report.read_text(encoding="utf-8")).plain
    assert f"run {when}" in plain
    assert f"duration {meta['protocol']['duration_s']:.3g} s of profile" in plain
    assert "stage driver sim" in plain and "camera driver sim" in plain
    x, y, z, yaw = meta["protocol"]["start_m"]
    start_um = json.dumps([float(f"{v * 1e6:.6g}") for v in (x, y, z)])
    assert f"start_m {start_um} um, yaw {float(yaw)} rad" in plain  # in um, rounded: not 5.99999999999995e-05
    assert "quantity value" in plain  # the calibration table has its header


def test_report_metrics_are_those_of_analyze_json(translation_report, translation_log, capsys):
    capsys.readouterr()
    assert main(["analyze", str(translation_log), "--json", "--quiet"]) == 0
    analysed = json.loads(capsys.readouterr().out)["metrics"]
    shown = Page(translation_report.read_text(encoding="utf-8")).metrics
    assert set(shown) == set(analysed) == {"b1", "b2"}
    for param, m in analysed.items():
        lag_ms = None if m["lag_s"] is None else 1e3 * m["lag_s"]
        want = [(m["rmse"], 4), (m["uncertainty"], 2), (m["rmse_pct"], 3), (m["bias"], 4), (lag_ms, 3),
                (m["rmse_aligned"], 4),
                (m["converged_s"], 3), (m["samples"], None)]
        cells = shown[param][1:]  # after the unit
        assert len(cells) == len(want), cells
        for (text, value), (expected, digits) in zip(cells, want):
            if expected is None:
                assert text == "-" and value is None
                continue
            assert float(value) == pytest.approx(expected, rel=1e-12, abs=1e-15)
            assert text == (str(expected) if digits is None else fmt(expected, digits))


def test_error_histogram_counts_the_samples_the_metrics_count(translation_log):
    prepared = prepare(translation_log, AnalysisOptions())
    result = estimate(prepared, None, {})
    keep = scored_mask(prepared, result.estimated)
    assert all(int(keep.sum()) == m["samples"] for m in result.metrics.values())


def test_report_of_a_foreign_log_has_estimates_and_tracks_but_no_metrics(foreign_report):
    text = foreign_report.read_text(encoding="utf-8")
    page = Page(text)
    _assert_self_contained(text, page)
    assert SECTIONS <= page.ids
    images = page.all("img")
    assert len(images) == 3  # estimates, tracks over the frame, frame intervals; no histogram, no stage
    for img in images:
        _png_of(img["src"])
    plain = page.plain
    assert "no expected values in this log: estimates only, no metrics" in plain
    # no stage, events or segments in a foreign log: a note each, not an empty panel
    assert "no stage readings in this log" in plain and not page.all("table", "following")
    assert "no events in this log" in plain and "no protocol segments in this log" in plain
    assert "50 frames, 0 dropped (frame numbers missing), 0 stalls" in plain  # 25 fps, every frame there
    assert "no expected values in this log: no error histogram" in plain
    assert not page.metrics and 'class="metrics"' not in text
    assert "fdls / translation" in plain and "from --scale / --center" in plain
    # the log's own text is escaped, not markup; a long value is cut
    assert "<script>" not in text and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; co" in text
    assert "y" * 200 not in plain.split("whole value")[0]
    assert "whole value (5000 characters)" in plain


def test_report_bad_input_exits_2_with_one_line(tmp_path, translation_log, capsys):
    def one_line_error(argv, needle):
        capsys.readouterr()
        assert main(argv) == 2
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert captured.out == ""

    out = tmp_path / "r.html"
    one_line_error(["report", str(tmp_path / "missing.mcap"), "-o", str(out)], "no such file")
    one_line_error(["report", str(translation_log), "-o", str(translation_log)], "that is the log itself")
    one_line_error(["report", str(translation_log), "-o", str(tmp_path / "r.mcap")], "expected an .html file")
    one_line_error(["report", str(translation_log), "-o", str(tmp_path / "no" / "r.html")], "no such folder")
    one_line_error(["report", str(translation_log), "-o", str(out), "--set", "tau_p"], "expected KEY=VALUE")
    one_line_error(["report", str(translation_log), "-o", str(out), "--estimator", "nope"], "nope")
    capsys.readouterr()
    with pytest.raises(SystemExit) as exited:  # argparse's own usage errors exit 2 from the parser
        main(["report", str(translation_log), "-o", str(out), "--bogus"])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unrecognized arguments: --bogus" in err[0], err
    assert not out.exists() and not list(tmp_path.iterdir())


# ---- the hardware: stage, frames, segments, events ---------------------------------------------

def _raw_messages(path: Path, topic: str) -> list[tuple[int, object]]:
    """(log time ns, payload) of one topic, read with the mcap library alone (not rig's reader):
    JSON parsed, protobuf decoded by mcap-protobuf-support."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=[topic]) if topic == "/events" else (
                (s, c, m, json.loads(m.data)) for s, c, m in reader.iter_messages(topics=[topic])):
            out.append((message.log_time, decoded))
    return out


def _raw_metadata(path: Path) -> dict[str, dict]:
    """The metadata records as the mcap library reads them, JSON-encoded values decoded."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        records = {}
        for record in make_reader(f).iter_metadata():
            values = dict(record.metadata)
            for key in json.loads(values.pop("_json", "[]")):
                values[key] = json.loads(values[key])
            records[record.name] = values
    return records


def _profile_start_ns(path: Path) -> int:
    meta = _raw_metadata(path)
    return meta["clock"]["time_offset_ns"] + round(meta["run"]["profile_start_s"] * 1e9)


def test_report_stage_following_error_is_the_logs_actual_minus_commanded(translation_report, translation_log):
    commands = _raw_messages(translation_log, "/stage/command")
    readings = _raw_messages(translation_log, "/stage/actual")
    ct = np.array([ns for ns, _ in commands], dtype=np.int64)
    at = np.array([ns for ns, _ in readings], dtype=np.int64)
    cx = np.array([m["position"][0] for _, m in commands])
    ax = np.array([m["position"][0] for _, m in readings])
    inside = (at >= ct.min()) & (at <= ct.max())
    error = ax[inside] - np.interp((at[inside] - ct[0]) / 1e9, (ct - ct[0]) / 1e9, cx)
    rms, worst = float(np.sqrt(np.mean(error ** 2))), float(np.abs(error).max())
    page = Page(translation_report.read_text(encoding="utf-8"))
    rows = page.body("following")
    assert [row[0][0] for row in rows] == ["x"]  # the one moving axis: the protocol moves along x only
    (_, unit, (_, rms_um), (_, max_um), (compared, _)) = rows[0]
    assert unit[0] == "um" and int(compared) == int(inside.sum()) > 1000
    assert float(rms_um) == pytest.approx(1e6 * rms, rel=1e-6)
    assert float(max_um) == pytest.approx(1e6 * worst, rel=1e-6)
    # the simulated stage lags its setpoints by servo_lag: at 6 um/s that is the error while moving
    lag = _raw_metadata(translation_log)["hardware"]["stage"]["servo_lag"]
    assert float(max_um) == pytest.approx(lag * 6.0, abs=0.01)
    assert any(a.get("alt", "").startswith("stage commanded and actual") for a in page.all("img"))


def test_report_segments_are_the_protocols_with_their_velocities(translation_report, translation_log):
    segments = _raw_metadata(translation_log)["protocol"]["segments"]
    rows = Page(translation_report.read_text(encoding="utf-8")).body("segments")
    assert [row[0][0] for row in rows] == [name for name, _, _ in segments]
    for row, (_, start, end) in zip(rows, segments):
        assert float(row[1][1]) == start and float(row[2][1]) == end
    by_name = {row[0][0]: row for row in rows}
    # the protocol: 6 um/s along +x, dwell, 6 um/s along -x (speed, then vx)
    assert [c[0] for c in by_name["forward"][4:]] == ["6", "6"]
    assert [c[0] for c in by_name["back"][4:]] == ["6", "-6"]
    assert [c[0] for c in by_name["stop"][4:]] == ["0", "0"]
    assert by_name["accelerate"][4][0] == "-"  # 6 ms: shorter than the setpoint interval, not resolved


def test_report_events_are_the_logs_at_profile_time(translation_report, translation_log):
    events = _raw_messages(translation_log, "/events")
    start = _profile_start_ns(translation_log)
    rows = Page(translation_report.read_text(encoding="utf-8")).body("events")
    assert len(rows) == len(events) > 5
    for row, (ns, message) in zip(rows, events):
        assert float(row[0][1]) == pytest.approx((ns - start) / 1e9, abs=1e-9)
        assert row[3][0] == message.message
    texts = [row[3][0] for row in rows]
    assert "profile started" in texts and texts[-1] == "verdict: trustworthy"


@pytest.fixture(scope="module")
def faulty_camera_report(tmp_path_factory):
    """A run whose camera drops frames and stalls once: its report, and its log."""
    log = tmp_path_factory.mktemp("faulty") / "faulty.mcap"
    code, _ = _quiet_main(["run", str(ROOT / "protocols" / "nanocube_translation_x.py"), "--camera",
                           "sim?drop=0.03&stall=0.3&stall_at=4", "--out", str(log), "--seed", "5"])
    assert code == 3  # not trustworthy: dropped frames, a stall
    code, _ = _quiet_main(["report", str(log)])
    assert code == 3  # as rig analyze
    return log.with_suffix(".html"), log


def test_report_frame_intervals_count_what_the_verdict_counts(faulty_camera_report):
    from rig.core.verdict import VerdictSettings

    report, log = faulty_camera_report
    features = _raw_messages(log, "/features")
    seq = np.array([m["seq"] for _, m in features])
    t = np.array([ns for ns, _ in features], dtype=np.int64) / 1e9
    interval = np.diff(t)
    nominal = 1.0 / _raw_metadata(log)["capture"]["fps"]
    dropped = int(np.sum(np.diff(seq) - 1))
    stalls = int(np.sum(interval > VerdictSettings().stall_factor * nominal))
    assert dropped > 3 and stalls > dropped // 2  # the camera really dropped frames and stalled
    verdict = _raw_metadata(log)["verdict"]["stats"]
    assert (verdict["frames"], verdict["dropped"], verdict["stalls"]) == (len(seq), dropped, stalls)
    page = Page(report.read_text(encoding="utf-8"))
    plain = page.plain
    assert (f"{len(seq)} frames, {dropped} dropped (frame numbers missing), {stalls} stalls "
            f"({verdict['hidden_stalls']} with no frame number missing), longest interval "
            f"{fmt(1e3 * interval.max(), 4)} ms") in plain
    assert f"{fmt(VerdictSettings().stall_factor, 3)}x the nominal {fmt(1e3 * nominal, 4)} ms" in plain
    png = _png_of(next(a["src"] for a in page.all("img") if a["alt"].startswith("frame-to-frame interval")))
    assert _colour_pixels(png, (14, 127, 255)) > 100  # tab:orange: the frames after a drop are marked
    assert "dropped_frames" in plain and "stall" in plain  # the verdict box says why


# ---- rendered in a browser -------------------------------------------------------------------

def _require_chromium() -> None:
    if not os.access(CHROMIUM, os.X_OK):
        if os.environ.get("RIG_REQUIRE_CHROMIUM"):
            pytest.fail(f"RIG_REQUIRE_CHROMIUM is set but {CHROMIUM} is missing (apt-get install chromium)")
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")


def screenshot(page: Path, png: Path, profile: Path, size=(1280, 2400)) -> np.ndarray:
    """Headless Chromium's screenshot of the page, offline, in its own process group (killed on timeout)."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", f"--screenshot={png}", f"--window-size={size[0]},{size[1]}",
           page.resolve().as_uri()]
    log = png.with_suffix(".log")
    with open(log, "wb") as output:
        proc = subprocess.Popen(cmd, stdout=output, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                process_group=0)
        try:
            code = proc.wait(timeout=RENDER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)  # the browser's helpers, if any are left
            proc.wait()
    tail = log.read_text(errors="replace")[-2000:]
    assert code == 0, f"chromium {'timed out' if code is None else f'exited {code}'}: {tail}"
    assert png.exists() and png.stat().st_size > 50_000, tail
    image = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[:2] == (size[1], size[0])
    return image


def _colour_pixels(image: np.ndarray, bgr: tuple[int, int, int], tol: int = 40) -> int:
    return int(np.all(np.abs(image.astype(int) - np.array(bgr)) <= tol, axis=2).sum())


@pytest.mark.timeout(120)
@pytest.mark.parametrize("which", ["translation", "foreign"])
def test_report_renders_in_headless_chromium(which, request, tmp_path):
    _require_chromium()
    page = request.getfixturevalue(f"{which}_report")
    start = time.monotonic()
    image = screenshot(page, tmp_path / f"{which}.png", tmp_path / "profile")
    assert time.monotonic() - start < RENDER_TIMEOUT_S
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    assert grey.std() > 20  # not a blank page
    assert (grey < 60).sum() > 5_000  # text and axes
    orange = _colour_pixels(image, (14, 127, 255))  # tab:orange, the tracks over the frame
    red = _colour_pixels(image, (40, 39, 214))  # tab:red, estimated line and the last-position cross
    blue = _colour_pixels(image, (191, 139, 64), tol=45)  # tab:blue at alpha 0.85, the error histogram
    assert orange > 200, orange
    assert red > 100, red
    if which == "translation":
        assert blue > 5_000, blue  # the histogram's bars
    # the plots are drawn where the page puts them: the first image fills the top of the page
    top = image[200:800]
    assert _colour_pixels(top, (40, 39, 214)) > 50


def test_chromium_is_installed_when_ci_requires_it():
    if os.environ.get("RIG_REQUIRE_CHROMIUM"):
        assert os.access(CHROMIUM, os.X_OK) and shutil.which(CHROMIUM)
