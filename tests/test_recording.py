"""Session recording (rerun files) and their playback: write, verify, read back, report, crash, refuse."""

import os
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from npmo.runtime.cli import main
from npmo.runtime.recording import SessionRecorder, depth_points, layout_rgb, object_colour
from npmo.runtime.replay import RecordingError, format_session, read_session

RERUN = Path(sys.executable).parent / "rerun"
M = 8
CELL = 0.03


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


T_BASE_GRID = _pose(np.eye(3), [0.25, -0.12, 0.0])
# looking straight down from 0.5 m: optical x right = base -y, y down = base -x, z forward = base -z
T_BASE_CAM = _pose(np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=float), [0.37, 0.0, 0.5])
INFO = {"robot": "ur3 (sim)", "planner": "mcts", "seed": 7, "instance": {"objects": 2, "walls": 1}}


def _layout(a, b):
    g = np.zeros((M, M), dtype=np.int64)
    g[0, :] = 1
    g[a] = 2
    g[b] = 3
    return g


def write_session(path, cycles=3, summary=True, recorder=None):
    """A small synthetic session with every call the cycle makes."""
    rec = recorder or SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M)
    rng = np.random.default_rng(0)
    rec.transition("IDLE", "CONNECT", "operator start")
    rec.transition("CONNECT", "HOME", "arm and camera connected")
    for c in range(1, cycles + 1):
        rec.start_cycle(c)
        rec.transition("HOME" if c == 1 else "VERIFY", "PERCEIVE", "ready" if c == 1 else "layout differs from target")
        depth = np.full((24, 32), 0.5, dtype=np.float32)
        depth[:2] = 0.0
        rec.depth(depth, 30.0, 30.0, 16.0, 12.0, T_BASE_CAM)
        rec.transition("PERCEIVE", "PLAN", "layout estimated")
        rec.layouts(target=_layout((4, 4), (6, 2)), perceived=_layout((3, c), (6, 2)), predicted=_layout((3, c + 1), (6, 2)))
        rec.transition("PLAN", "EXECUTE", "one action planned")
        cells = np.array([[3, c, 0], [3, c + 1, 0]])
        rec.action(obj=0, name="box", primitive="straight", grid_path=cells, path_base=rng.random((4, 3)))
        t = np.linspace(0.0, 1.0, 20)
        rec.motion(commanded=rng.random((4, 3)), measured_t=t, measured=rng.random((20, 3)), q=rng.random((20, 6)))
        rec.transition("EXECUTE", "VERIFY", "push done")
        rec.timings({"perceive": 0.01 * c, "plan": 0.2, "execute": 1.5, "record": 0.005})
    if summary:
        rec.transition("VERIFY", "DONE", "layout matches target")
        rec.summary({"outcome": "done", "cycles": cycles, "pushes": cycles, "mismatches": 0})
    rec.close()
    return path


@pytest.fixture(scope="module")
def strict_rerun():
    before = rr.strict_mode()
    rr.set_strict_mode(True)  # a misuse of rerun's API raises in the tests instead of warning
    yield
    rr.set_strict_mode(before)


@pytest.fixture(scope="module")
def session_file(tmp_path_factory, strict_rerun):
    return write_session(tmp_path_factory.mktemp("rec") / "session.rrd")


def test_recorded_file_verifies_and_has_a_blueprint(session_file):
    done = subprocess.run([str(RERUN), "rrd", "verify", str(session_file)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr + done.stdout
    from rerun.chunk import RrdReader

    assert len(RrdReader(str(session_file)).blueprints()) == 1


def test_read_session_gets_the_session_back(session_file):
    log = read_session(session_file)
    assert log.complete and not log.truncated and log.outcome == "done"
    assert log.cycles == 3 and log.cycle_numbers == [1, 2, 3]
    assert log.session_info["robot"] == "ur3 (sim)" and log.session_info["instance"] == {"objects": 2, "walls": 1}
    assert log.session_info["grid_size"] == M
    assert log.transitions[:2] == [(None, "IDLE", "CONNECT", "operator start"), (None, "CONNECT", "HOME", "arm and camera connected")]
    assert log.transitions[2] == (1, "HOME", "PERCEIVE", "ready")
    assert log.transitions[-1] == (3, "VERIFY", "DONE", "layout matches target")
    assert len(log.transitions) == 2 + 3 * 4 + 1
    assert log.actions == [(c, "push box (object 0) straight, 1 cell") for c in (1, 2, 3)]
    assert log.timings["perceive"] == pytest.approx([0.01, 0.02, 0.03])
    assert set(log.timings) == {"perceive", "plan", "execute", "record"}
    assert log.summary == {"outcome": "done", "cycles": 3, "pushes": 3, "mismatches": 0}


def test_replay_summary_prints_the_session(session_file, capsys):
    assert main(["replay", str(session_file), "--summary"]) == 0
    out = capsys.readouterr().out
    assert "complete, outcome done" in out
    assert "before the first cycle: IDLE -> CONNECT -> HOME" in out
    lines = out.splitlines()
    cycle2 = next(line for line in lines if line.strip().startswith("2 "))
    assert "VERIFY -> PERCEIVE -> PLAN -> EXECUTE -> VERIFY" in cycle2 and "push box (object 0) straight" in cycle2
    assert any(line.startswith("perceive") and "20.0 ms" in line and "30.0 ms" in line for line in lines)
    assert any(line.startswith("execute") and "1.50 s" in line for line in lines)


WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    import test_recording as t
    from npmo.runtime.recording import SessionRecorder
    rec = SessionRecorder(sys.argv[1], session_info=t.INFO, T_base_grid=t.T_BASE_GRID, cell_size=t.CELL, grid_size=t.M)
    rec.close = lambda: None  # the writer "dies": nothing is finished
    t.write_session(sys.argv[1], cycles=2, summary=False, recorder=rec)
    rec.start_cycle(3)
    rec.transition("VERIFY", "PERCEIVE", "about to die")
    print("ready", flush=True)
    time.sleep(60)
""")


def test_killed_writer_leaves_a_readable_incomplete_file(tmp_path):
    path = tmp_path / "killed.rrd"
    code = WRITER.format(tests=str(Path(__file__).parent))
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.kill()  # SIGKILL: no atexit, no flush, no footer
        proc.wait(timeout=30)
    log = read_session(path)
    assert not log.complete and log.outcome is None and log.summary is None
    assert {1, 2} <= set(log.cycle_numbers)
    assert log.actions[:2] == [(1, "push box (object 0) straight, 1 cell"), (2, "push box (object 0) straight, 1 cell")]
    assert log.timings["plan"][:2] == [0.2, 0.2]
    assert "INCOMPLETE" in format_session(log)


def test_a_cut_short_last_message_is_read_up_to_the_one_before(session_file, tmp_path):
    data = session_file.read_bytes()
    offset, starts = 12, []  # rerun 0.41's framing: 12-byte header, then (kind u64, length u64) + payload
    while offset + 16 <= len(data):
        starts.append(offset)
        offset += 16 + struct.unpack_from("<QQ", data, offset)[1]
    cut = starts[len(starts) // 2] + 20  # inside a message half-way through the file
    broken = tmp_path / "cut.rrd"
    broken.write_bytes(data[:cut])
    log = read_session(broken)
    assert log.truncated and not log.complete
    assert log.transitions[0] == (None, "IDLE", "CONNECT", "operator start")
    assert len(log.transitions) < len(read_session(session_file).transitions)


def test_an_existing_path_is_refused_and_left_unchanged(tmp_path):
    path = tmp_path / "taken.rrd"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError) as exc:
        SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M)
    assert "\n" not in str(exc.value) and str(path) in str(exc.value)
    assert path.read_bytes() == b"precious"


def test_a_file_that_is_not_a_recording_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "notes.rrd"
    bad.write_text("not a recording\n")
    for target in (bad, tmp_path / "missing.rrd"):
        with pytest.raises(RecordingError) as exc:
            read_session(target)
        assert isinstance(exc.value, ValueError) and str(target) in str(exc.value) and "\n" not in str(exc.value)
        assert main(["replay", str(target), "--summary"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(target) in err[0] and "Traceback" not in err[0]
    bad.write_bytes(b"RRF2" + b"\x00" * 40)  # the right magic, then garbage
    with pytest.raises(RecordingError):
        read_session(bad)
    foreign = tmp_path / "foreign.rrd"  # a rerun recording, but not a session
    other = rr.RecordingStream("someone_else")
    other.save(foreign)
    other.log("points", rr.Points3D([[0.0, 0.0, 0.0]]))
    other.flush()
    other.disconnect()
    with pytest.raises(RecordingError, match="not an npmo session"):
        read_session(foreign)


def test_replay_without_a_display_exits_2_with_one_line(session_file, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(session_file)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "display" in err[0] and "--summary" in err[0] and captured.out == ""


def test_replay_with_a_display_opens_the_viewer_on_the_file(session_file, monkeypatch):
    import npmo.runtime.commands.replay as command

    monkeypatch.setenv("DISPLAY", ":0")
    calls = []
    monkeypatch.setattr(command.subprocess, "call", lambda argv: calls.append(argv) or 0)
    assert main(["replay", str(session_file)]) == 0
    assert calls == [[str(RERUN), str(session_file)]]


def test_close_is_idempotent_and_the_context_manager_closes_on_an_exception(tmp_path, strict_rerun):
    path = tmp_path / "boom.rrd"
    with pytest.raises(KeyError):
        with SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M) as rec:
            rec.start_cycle(1)
            rec.transition("PERCEIVE", "FAULT", "camera lost")
            raise KeyError("camera")
    assert rec.closed
    rec.close()
    with pytest.raises(ValueError):
        rec.start_cycle(2)
    assert rec.seconds_spent > 0
    log = read_session(path)
    assert not log.complete and log.transitions == [(1, "PERCEIVE", "FAULT", "camera lost")]
    assert log.errors and "KeyError" in log.errors[0]
    assert "FAULT (camera lost)" in format_session(log)


def test_layout_colours_are_stable_per_object():
    a = layout_rgb(_layout((4, 4), (6, 2)))
    b = layout_rgb(np.array([[3, 0], [1, 2]]))
    assert a.shape == (M, M, 3) and a.dtype == np.uint8
    assert tuple(a[4, 4]) == tuple(b[1, 1]) == object_colour(0)
    assert tuple(a[6, 2]) == tuple(b[0, 0]) == object_colour(1) != object_colour(0)
    assert tuple(a[0, 0]) == tuple(b[1, 0]) and tuple(a[1, 1]) == (255, 255, 255)
    assert len({object_colour(k) for k in range(40)}) == 40
    with pytest.raises(ValueError):
        layout_rgb(np.zeros((3, 4), dtype=int))


def test_depth_points_are_subsampled_valid_and_in_the_base_frame():
    depth = np.full((480, 640), 0.5, dtype=np.float32)
    depth[:, :100] = 0.0
    depth[0, 320] = 0.5
    p = depth_points(depth, 600.0, 600.0, 320.0, 240.0, T_BASE_CAM)
    assert 0 < len(p) <= 20_000 and np.isfinite(p).all()
    assert np.allclose(p[:, 2], 0.0, atol=1e-6)  # 0.5 m straight down from 0.5 m: the table
    centre = depth_points(np.full((1, 1), 0.5, np.float32), 600.0, 600.0, 0.0, 0.0, T_BASE_CAM)
    assert np.allclose(centre, [[0.37, 0.0, 0.0]])


def test_the_session_recorder_and_the_null_recorder_have_the_cycles_recorder_methods():
    import inspect

    from npmo.runtime.session_log import NullRecorder, Recorder

    methods = [n for n, v in vars(Recorder).items() if callable(v) and not n.startswith("_")]
    assert {"start_cycle", "transition", "depth", "layouts", "action", "motion", "timings", "summary"} <= set(methods)
    for cls in (SessionRecorder, NullRecorder):
        for name in methods:
            assert inspect.signature(getattr(cls, name)) == inspect.signature(getattr(Recorder, name)), (cls, name)
    assert isinstance(NullRecorder(), Recorder)


def test_layouts_are_segmentation_images_whose_classes_name_each_object(tmp_path):
    path = tmp_path / "seg.rrd"
    objects = [("red box", (200, 30, 30)), ("bar", (30, 30, 200))]
    with SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M,
                         objects=objects) as rec:
        rec.start_cycle(1)
        rec.layouts(target=_layout((4, 4), (6, 2)))
    from rerun.chunk import RrdReader

    chunks = [c for c in RrdReader(str(path)).stream().filter(content=["/layout/**", "/layout"])]
    kinds = " ".join(str(c.to_record_batch().schema) for c in chunks)
    assert "SegmentationImage" in kinds and "AnnotationContext" in kinds, kinds
    boxes = [c for c in RrdReader(str(path)).stream().filter(content=["/world/grid_frame/**"])]
    assert any("Boxes3D" in str(c.to_record_batch().schema) for c in boxes)
    context = " ".join(str(c.to_record_batch().to_pydict()) for c in chunks if c.entity_path == "/layout")
    assert "red box" in context and "bar" in context and "wall" in context, context[:500]


def test_the_ur3_is_in_the_recording_and_posed_by_the_joint_angles(tmp_path):
    from rerun.chunk import RrdReader

    from npmo.runtime.robot_view import ARM_JOINTS, URDF_ROOT

    path = tmp_path / "robot.rrd"
    with SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M) as rec:
        rec.start_cycle(1)
        q = np.array([[0.0, -1.57, 0.0, -1.57, 0.0, 0.0], [0.1, -1.5, 0.2, -1.5, 0.1, 0.3]])
        tcp = np.array([[0.3, 0.0, 0.1], [0.31, 0.0, 0.1]])
        rec.motion(commanded=tcp, measured_t=np.array([0.0, 0.1]), measured=tcp, q=q)
    chunks = list(RrdReader(str(path)).stream().filter(content=["/world/robot/**", "/world/robot"]))
    entities = {c.entity_path for c in chunks}
    assert any("Mesh3D" in str(c.to_record_batch().schema) or "Asset3D" in str(c.to_record_batch().schema)
               for c in chunks), "no link geometry"
    for name in ARM_JOINTS:  # every joint animated on arm_time, and posed on the cycle timeline
        assert f"/world/robot/joints/{name}" in entities and f"/world/robot/pose/{name}" in entities
    mount = " ".join(str(c.to_record_batch().to_pydict()) for c in chunks if c.entity_path == "/world/robot/mount")
    assert URDF_ROOT in mount and "tf#/world" in mount
    plain = tmp_path / "plain.rrd"
    with SessionRecorder(plain, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL, grid_size=M, robot_model=False):
        pass
    assert not list(RrdReader(str(plain)).stream().filter(content=["/world/robot/**"]))


def test_sim_viewer_needs_a_recording_and_a_display_and_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    assert main(["sim", "--objects", "3", "--seed", "1", "--viewer"]) == 2
    assert "--record" in capsys.readouterr().err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "live.rrd"
    assert main(["sim", "--objects", "3", "--seed", "1", "--viewer", "--record", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0] and not out.exists()


def test_a_live_viewer_that_never_starts_leaves_the_file_recording(tmp_path, monkeypatch, caplog):
    import npmo.runtime.recording as recording

    monkeypatch.setattr(recording.rr, "spawn", lambda **kwargs: None)  # a viewer that never listens
    monkeypatch.setattr(recording, "LIVE_START_S", 0.5)
    monkeypatch.setattr(recording, "LIVE_PORT", _free_port())
    path = tmp_path / "live.rrd"
    with caplog.at_level("WARNING"):
        write_session(path, recorder=SessionRecorder(path, session_info=INFO, T_base_grid=T_BASE_GRID, cell_size=CELL,
                                                     grid_size=M, live_viewer=True))
    assert "did not start" in caplog.text
    assert subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True).returncode == 0
    assert read_session(path).summary is not None


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
