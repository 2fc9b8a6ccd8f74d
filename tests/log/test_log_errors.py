"""Files that cannot be read as asked give one clear LogError naming the file."""
import pytest
from mcap.reader import make_reader

from rig.log.reader import LogError, LogReader
from rig.log.writer import Recorder


def test_missing_file(tmp_path):
    path = tmp_path / "nope.mcap"
    with pytest.raises(LogError, match=f"{path}: no such file"):
        LogReader(path)


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("these are my lab notes\n")
    with pytest.raises(LogError, match=f"{path}: not an MCAP file \\(it starts with b'these ar'\\)"):
        LogReader(path)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="not an MCAP file \\(the file is empty\\)"):
        LogReader(empty)
    with pytest.raises(LogError, match="is a directory"):
        LogReader(tmp_path)


def test_no_image_topic_lists_the_topics(tmp_path):
    path = tmp_path / "stage_only.mcap"
    with Recorder(path) as rec:
        rec.command(0.0, [0] * 4, [0] * 4, "hold")
        rec.event(0.0, "info", "no camera")
    with LogReader(path) as log:
        with pytest.raises(LogError) as error:
            next(log.frames())
        assert str(error.value) == f"{path} has no image topic (topics: /stage/command, /events)"
        with pytest.raises(LogError, match="/stage/command has schema 'rig.StageCommand', not an image schema"):
            next(log.frames("/stage/command"))
        with pytest.raises(LogError, match="no topic '/estimate' \\(topics: /stage/command, /events\\)"):
            next(log.messages("/estimate"))


def test_a_log_cut_before_its_first_flush_has_no_topics(tmp_path):
    path = tmp_path / "cut.mcap"
    rec = Recorder(path, flush_interval=60.0)
    rec.command(0.0, [0] * 4, [0] * 4, "hold")  # still in the open chunk, not on disk
    with LogReader(path) as log:
        assert not log.complete
        assert log.summary()["topics"] == [] and log.summary()["duration"] == 0.0
        with pytest.raises(LogError, match="has no image topic \\(topics: none\\)"):
            next(log.frames())
    rec.close()


def test_a_corrupt_chunk_is_skipped_and_reported(tmp_path):
    path = tmp_path / "corrupt.mcap"
    with Recorder(path, chunk_size=500) as rec:
        for i in range(50):
            rec.command(i * 0.01, [i, 0, 0, 0], [0] * 4, "ramp")
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 3
    chunk = chunks[1]
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle:middle + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    with LogReader(path) as log:
        read = [m["position"][0] for _, m in log.messages("/stage/command")]
        assert log.losses == [f"chunk at byte {chunk.chunk_start_offset} unreadable (CRC mismatch): "
                              f"{50 - len(read)} messages ({50 - len(read)} /stage/command), "
                              f"t {chunk.message_start_time / 1e9:.2f}-{chunk.message_end_time / 1e9:.2f} s, lost"]
    lost = {round(chunk.message_start_time / 1e7) + k for k in range(50 - len(read))}
    assert read == [i for i in range(50) if i not in lost]
