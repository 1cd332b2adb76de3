"""The operator's console: confirmations, questions and keys, through StringIO, os.pipe() and a pseudo-terminal."""

import io
import os
import pty
import termios
import threading
import time

import pytest

from npmo.runtime.operator_console import ESC, HELP, KeyboardControl, ask, confirm

WAIT_S = 5.0


def _wait_until(predicate, timeout: float = WAIT_S) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


class Calls:
    """Records the callbacks (and the thread they ran on)."""

    def __init__(self, fail: str | None = None):
        self.names: list[str] = []
        self.threads: set[str] = set()
        self.fail = fail

    def __getattr__(self, name: str):
        if not name.startswith("on_"):
            raise AttributeError(name)

        def call() -> None:
            self.names.append(name[3:])
            self.threads.add(threading.current_thread().name)
            if name[3:] == self.fail:
                raise RuntimeError("controller unreachable")
        return call

    def control(self, inp, out) -> KeyboardControl:
        return KeyboardControl(self.on_pause, self.on_resume, self.on_abort, input_stream=inp, output_stream=out)

    def wait_for(self, n: int) -> list[str]:
        assert _wait_until(lambda: len(self.names) >= n), self.names
        return self.names


@pytest.fixture
def pipe():
    """(write: bytes -> None, close_writer, reader stream): an os.pipe() with a text stream on its read end."""
    r, w = os.pipe()
    reader = os.fdopen(r, "r")
    state = {"w": w}

    def write(data: bytes) -> None:
        os.write(state["w"], data)

    def close_writer() -> None:
        if state["w"] is not None:
            os.close(state["w"])
            state["w"] = None

    yield write, close_writer, reader
    close_writer()
    reader.close()


@pytest.fixture
def terminal():
    """(master fd, slave stream): a pseudo-terminal in its default (canonical, echoing) mode."""
    master, slave = pty.openpty()
    stream = os.fdopen(slave, "r")
    yield master, stream
    stream.close()
    os.close(master)


# ---------------------------------------------------------------------------------------------
# confirm


def test_confirm_prints_what_will_happen_and_takes_the_exact_word():
    out = io.StringIO()
    assert confirm(["the pad goes home", "then 3 pushes"], "move", io.StringIO("move\n"), out) is True
    text = out.getvalue()
    assert text.startswith("the pad goes home\nthen 3 pushes\nType 'move' and Enter to go on (anything else cancels): ")
    assert text.endswith("move\n")  # piped input is echoed into the log
    assert confirm([], "move", io.StringIO("  move \n"), io.StringIO()) is True  # surrounding spaces aside


@pytest.mark.parametrize("typed", ["", "\n", "   \n", "Move\n", "MOVE\n", "yes\n", "y\n", "moved\n", "move it\n", "mo\n"])
def test_confirm_refuses_anything_else(typed):
    out = io.StringIO()
    assert confirm(["x"], "move", io.StringIO(typed), out) is False
    assert "cancelled" in out.getvalue()


def test_confirm_at_end_of_input_refuses_and_says_so(pipe):
    write, close_writer, reader = pipe
    close_writer()  # stdin redirected from nothing: never an implicit yes
    out = io.StringIO()
    assert confirm(["x"], "move", reader, out) is False
    assert out.getvalue().endswith("cancelled: no answer\n")


def test_confirm_through_a_pipe(pipe):
    write, close_writer, reader = pipe
    write(b"move\n")
    assert confirm(["x"], "move", reader, io.StringIO()) is True
    write(b"nope\n")
    assert confirm(["x"], "move", reader, io.StringIO()) is False


def test_assume_yes_confirms_without_reading():
    inp, out = io.StringIO("no\n"), io.StringIO()
    assert confirm(["the pad goes home"], "move", inp, out, assume_yes=True) is True
    assert inp.read() == "no\n" and "confirmed without asking" in out.getvalue()
    assert "the pad goes home" in out.getvalue()  # what will happen is still shown


def test_ctrl_c_refuses():
    class Interrupted(io.StringIO):
        def readline(self, *a):
            raise KeyboardInterrupt

    assert confirm(["x"], "move", Interrupted(), io.StringIO()) is False
    assert ask("go on?", ("unlock", "abort"), Interrupted(), io.StringIO()) is None


def test_confirm_and_ask_refuse_bad_words():
    with pytest.raises(ValueError):
        confirm(["x"], "", io.StringIO("\n"), io.StringIO())
    with pytest.raises(ValueError):
        confirm(["x"], " move", io.StringIO("move\n"), io.StringIO())
    with pytest.raises(ValueError):
        ask("?", (), io.StringIO(), io.StringIO())


def _in_thread(fn):
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("value", fn()), daemon=True)
    thread.start()
    return thread, result


def test_confirm_on_a_terminal_discards_what_was_typed_before(terminal):
    master, slave = terminal
    os.write(master, b"move\n")  # typed ahead, before the question was shown
    assert _wait_until(lambda: termios.tcgetattr(slave)[3] & termios.ICANON)
    time.sleep(0.05)
    out = io.StringIO()
    thread, result = _in_thread(lambda: confirm(["x"], "move", slave, out))
    assert _wait_until(lambda: "Type 'move'" in out.getvalue())
    os.write(master, b"no\n")
    thread.join(WAIT_S)
    assert result == {"value": False}
    thread, result = _in_thread(lambda: confirm(["x"], "move", slave, out))
    assert _wait_until(lambda: out.getvalue().count("Type 'move'") == 2)
    os.write(master, b"move\n")
    thread.join(WAIT_S)
    assert result == {"value": True}


# ---------------------------------------------------------------------------------------------
# ask


@pytest.mark.parametrize("typed, answer", [("unlock\n", "unlock"), ("abort\n", "abort"), (" unlock \n", "unlock"),
                                           ("maybe\nunlock\n", "unlock"), ("\n\nabort\n", "abort"),
                                           ("UNLOCK\nx\ny\n", None), ("a\nb\nc\nunlock\n", None), ("", None),
                                           ("maybe\n", None)])
def test_ask(typed, answer):
    out = io.StringIO()
    assert ask("protective stop: unlock it and go on?", ("unlock", "abort"), io.StringIO(typed), out) == answer
    assert out.getvalue().startswith("protective stop: unlock it and go on? [unlock/abort]: ")
    if typed.startswith("maybe"):
        assert "'maybe': please type one of unlock, abort" in out.getvalue()


def test_ask_tries_as_often_as_told():
    assert ask("?", ("yes", "no"), io.StringIO("x\nyes\n"), io.StringIO(), attempts=1) is None
    assert ask("?", ("yes", "no"), io.StringIO("x\nyes\n"), io.StringIO(), attempts=2) == "yes"


# ---------------------------------------------------------------------------------------------
# KeyboardControl


def test_keys_through_a_pipe(pipe):
    write, close_writer, reader = pipe
    calls, out = Calls(), io.StringIO()
    with calls.control(reader, out) as keys:
        assert keys.running and not keys.cbreak
        write(b"p\nr\nP\npause\nresume\n")
        assert calls.wait_for(5) == ["pause", "resume", "pause", "pause", "resume"]
        write(b"x\n?\nh\n\n")
        assert _wait_until(lambda: out.getvalue().count(HELP) == 4)  # started, x, ?, h
        write(b"a\np\nq\n")
        assert _wait_until(lambda: "already aborting" in out.getvalue())
    assert calls.names == ["pause", "resume", "pause", "pause", "resume", "abort"]
    assert calls.threads == {"npmo-keyboard"}  # the callbacks run on the reader thread
    text = out.getvalue()
    assert "'p': pause: the arm finishes the move under way, then holds (r resumes)" in text
    assert "'r': resume\n" in text and "'a': abort: stopping the arm\n" in text
    assert f"unknown key 'x'; {HELP}" in text
    assert "'p': ignored: the session is aborting" in text and "'q': already aborting" in text
    assert not keys.running


@pytest.mark.parametrize("line", ["a", "q", "A", "abort", "quit", ESC])
def test_every_abort_key(line):
    calls = Calls()
    with calls.control(io.StringIO(line + "\n"), io.StringIO()):
        assert calls.wait_for(1) == ["abort"]


def test_one_acknowledgement_line_per_key():
    calls, out = Calls(), io.StringIO()
    with calls.control(io.StringIO("p\nr\nz\na\n"), out) as keys:
        assert _wait_until(lambda: "input closed" in out.getvalue())
    lines = out.getvalue().splitlines()
    assert lines[0] == HELP and len(lines) == 6  # help, p, r, z, a, input closed
    assert keys.aborted


def test_end_of_input_ends_the_reader_only(pipe):
    write, close_writer, reader = pipe
    calls, out = Calls(), io.StringIO()
    keys = calls.control(reader, out).start()
    write(b"p")  # a last line without its newline still counts
    close_writer()
    assert calls.wait_for(1) == ["pause"]
    assert _wait_until(lambda: not keys.running)
    assert "input closed; keys are no longer read" in out.getvalue()
    keys.stop()
    keys.stop()  # idempotent


def test_stop_is_prompt_while_nothing_is_typed(pipe):
    write, close_writer, reader = pipe
    keys = Calls().control(reader, io.StringIO()).start()
    t0 = time.monotonic()
    keys.stop()
    assert time.monotonic() - t0 < 0.5 and not keys.running


def test_no_read_ahead_between_confirm_keys_and_ask(pipe):
    """One piped input answers the confirmation, drives the keys, then answers the question after the fault."""
    write, close_writer, reader = pipe
    write(b"move\np\n")
    assert confirm(["x"], "move", reader, io.StringIO()) is True
    calls = Calls()
    with calls.control(reader, io.StringIO()):
        assert calls.wait_for(1) == ["pause"]
    write(b"unlock\n")
    assert ask("unlock?", ("unlock", "abort"), reader, io.StringIO()) == "unlock"


def test_a_failing_callback_is_reported_and_the_keys_go_on():
    calls, out = Calls(fail="pause"), io.StringIO()
    with calls.control(io.StringIO("p\nr\n"), out):
        assert calls.wait_for(2) == ["pause", "resume"]
    assert "keyboard: pause failed: RuntimeError: controller unreachable" in out.getvalue()


def test_start_twice_is_refused():
    keys = Calls().control(io.StringIO(""), io.StringIO())
    with keys, pytest.raises(RuntimeError, match="already started"):
        keys.start()


# -- on a terminal -----------------------------------------------------------------------------


def _cbreak_on(attrs) -> bool:
    return not attrs[3] & termios.ICANON and not attrs[3] & termios.ECHO


def test_a_terminal_reads_single_keys_in_cbreak_mode_and_is_restored(terminal):
    master, slave = terminal
    before = termios.tcgetattr(slave)
    assert not _cbreak_on(before)
    calls, out = Calls(), io.StringIO()
    with calls.control(slave, out) as keys:
        during = termios.tcgetattr(slave)
        assert keys.cbreak and _cbreak_on(during)
        assert during[3] & termios.ISIG  # Ctrl-C still interrupts
        os.write(master, b"p")  # no Enter: cbreak
        assert calls.wait_for(1) == ["pause"]
        os.write(master, b"\x1b[A")  # an arrow key: an escape sequence, not Esc
        assert _wait_until(lambda: "unknown key '\\x1b[A'" in out.getvalue())
        os.write(master, b"x")
        assert _wait_until(lambda: "unknown key 'x'" in out.getvalue())
        os.write(master, b"r")
        assert calls.wait_for(2) == ["pause", "resume"]
        os.write(master, ESC.encode())  # Esc alone: abort
        assert calls.wait_for(3) == ["pause", "resume", "abort"]
        assert "Esc: abort: stopping the arm" in out.getvalue()
    assert termios.tcgetattr(slave) == before and not keys.cbreak


def test_the_terminal_is_restored_when_the_session_raises(terminal):
    master, slave = terminal
    before = termios.tcgetattr(slave)
    with pytest.raises(RuntimeError, match="fault"):
        with Calls().control(slave, io.StringIO()):
            assert _cbreak_on(termios.tcgetattr(slave))
            raise RuntimeError("fault")
    assert termios.tcgetattr(slave) == before


def test_the_terminal_is_restored_when_a_callback_raises(terminal):
    master, slave = terminal
    before = termios.tcgetattr(slave)
    calls, out = Calls(fail="abort"), io.StringIO()
    with calls.control(slave, out):
        os.write(master, b"a")
        assert calls.wait_for(1) == ["abort"]
        assert _wait_until(lambda: "abort failed" in out.getvalue())
    assert termios.tcgetattr(slave) == before


def test_a_terminal_in_a_special_mode_gets_exactly_that_mode_back(terminal):
    master, slave = terminal
    custom = termios.tcgetattr(slave)
    custom[3] &= ~termios.ECHO  # e.g. a password prompt's state
    custom[6][termios.VMIN] = 3
    termios.tcsetattr(slave, termios.TCSANOW, custom)
    before = termios.tcgetattr(slave)
    with Calls().control(slave, io.StringIO()):
        pass
    assert termios.tcgetattr(slave) == before


def test_confirm_after_keys_on_a_terminal_reads_a_line_again(terminal):
    master, slave = terminal
    calls = Calls()
    with calls.control(slave, io.StringIO()):
        os.write(master, b"p")
        calls.wait_for(1)
    assert not _cbreak_on(termios.tcgetattr(slave))  # canonical and echoing again: the operator sees the answer
    out = io.StringIO()
    thread, result = _in_thread(lambda: confirm(["x"], "move", slave, out))
    assert _wait_until(lambda: "Type 'move'" in out.getvalue())
    os.write(master, b"mo\x7fove\n")  # line editing works again (a backspace)
    thread.join(WAIT_S)
    assert result == {"value": True}


def test_the_terminal_is_restored_when_the_program_exits_without_stop(terminal):
    import subprocess
    import sys

    master, slave = terminal
    before = termios.tcgetattr(slave)
    fd = slave.fileno()
    script = ("import os, sys, termios\n"
              "from npmo.runtime.operator_console import KeyboardControl\n"
              f"tty = os.fdopen({fd}, 'r')\n"
              "keys = KeyboardControl(print, print, print, input_stream=tty, output_stream=sys.stdout).start()\n"
              "assert keys.cbreak and not termios.tcgetattr(tty)[3] & termios.ICANON\n"
              "sys.exit(3)  # no stop(): the atexit hook restores the terminal\n")
    done = subprocess.run([sys.executable, "-c", script], pass_fds=(fd,), capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, done.stderr
    assert termios.tcgetattr(slave) == before
