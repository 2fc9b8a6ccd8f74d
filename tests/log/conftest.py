import pytest

from drivers.interfaces import Frame
from tests.helpers.log_frames import noisy_image


@pytest.fixture
def make_frame():
    """make_frame(seq, t=seq/30, device_t=None, width=, height=, channels=) -> Frame."""
    def make(seq: int, t: float | None = None, device_t: float | None = None, **kw) -> Frame:
        return Frame(image=noisy_image(seq, **kw), t=seq / 30 if t is None else t, seq=seq,
                     device_t=device_t, encoding="rgb8" if kw.get("channels", 1) == 3 else "mono8")
    return make


def pytest_terminal_summary(terminalreporter):
    """The time and peak RSS each hostile-log probe measured (tests/helpers/hostile.py)."""
    from tests.helpers.hostile import MEASURED

    if MEASURED:
        terminalreporter.write_line("hostile logs: seconds, peak RSS MB (child process)")
        for case, (seconds, mb) in sorted(MEASURED.items()):
            terminalreporter.write_line(f"  {case:<40} {seconds:6.2f} s {mb:7.0f} MB")
