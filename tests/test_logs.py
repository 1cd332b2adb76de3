"""One logging set-up: the level from the command line, npmo's records on stderr, and while a
recorded session runs a text log beside the recording and the same records in it."""

import logging

import pytest

from npmo import logs


def test_the_level_comes_from_the_options():
    assert logs.level_of(0, None) == "warning" and logs.level_of(1, None) == "info"
    assert logs.level_of(5, None) == "debug" and logs.level_of(0, "error") == "error"
    with pytest.raises(ValueError, match="log level"):
        logs.configure("loud")


def test_configure_keeps_one_stderr_handler(capsys):
    logs.configure("info")
    logs.configure("info")
    named = [h for h in logs.package_logger().handlers if h.get_name() == "npmo-stderr"]
    assert len(named) == 1
    logging.getLogger("npmo.test").info("hello %d", 3)
    assert "INFO npmo.test: hello 3" in capsys.readouterr().err
    logs.configure("warning")
    logging.getLogger("npmo.test").info("quiet")
    assert "quiet" not in capsys.readouterr().err


class _Sink:
    def __init__(self):
        self.lines: list[tuple[str, str, str]] = []

    def log_text(self, level: str, logger: str, text: str) -> None:
        self.lines.append((level, logger, text))


def test_a_session_logs_beside_its_recording_and_into_it_then_stops(tmp_path):
    record, sink = str(tmp_path / "s.rrd"), _Sink()
    with logs.session_logging(record, sink):
        logging.getLogger("npmo.cycle").info("cycle 1: PERCEIVE -> PLAN")
        logging.getLogger("npmo.cycle").debug("not at info")
    logging.getLogger("npmo.cycle").info("after the session")
    text = (tmp_path / "s.rrd.log").read_text()
    assert "INFO npmo.cycle: cycle 1: PERCEIVE -> PLAN" in text and "not at info" not in text and "after" not in text
    assert sink.lines == [("INFO", "npmo.cycle", "cycle 1: PERCEIVE -> PLAN")]


def test_an_existing_text_log_is_never_overwritten(tmp_path):
    (tmp_path / "s.rrd.log").write_text("mine")
    with logs.session_logging(str(tmp_path / "s.rrd"), None):
        logging.getLogger("npmo.cycle").info("a record")
    assert (tmp_path / "s.rrd.log").read_text() == "mine"


def test_a_recorder_takes_log_records(tmp_path):
    import numpy as np

    from npmo.runtime.recording import SessionRecorder

    path = tmp_path / "r.rrd"
    with SessionRecorder(path, session_info={"robot": "test"}, T_base_grid=np.eye(4), cell_size=0.01, grid_size=8) as rec:
        with logs.session_logging(None, rec):
            logging.getLogger("npmo.cycle").warning("a warning")
    from rerun.chunk import RrdReader

    chunks = [c for c in RrdReader(str(path)).stream().filter(content=["/log"])]
    texts = [str(c.to_record_batch().column(i).to_pylist()) for c in chunks
             for i, f in enumerate(c.to_record_batch().schema) if "Text" in f.name]
    assert any("npmo.cycle: a warning" in t for t in texts), texts
