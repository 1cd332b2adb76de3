"""The operator's console at a real workcell: confirmations, questions after a fault, and keys while running.

- :func:`confirm` shows what will happen and goes on only when the operator types an exact word;
  anything else, an empty line, end of input or Ctrl-C is a refusal. Input that is not a terminal
  (a pipe, a file) is read like typed input, so the word must be in it: nothing is ever assumed,
  except with the caller's explicit ``assume_yes``.
- :func:`ask` asks for one of a few words ("unlock" or "abort" after a protective stop).
- :class:`KeyboardControl` reads single keys on a daemon thread while a session runs: ``p`` pause,
  ``r`` resume, ``a``/``q``/Esc abort, ``?``/``h`` help. On a terminal it switches to cbreak mode
  (keys arrive without Enter and are not echoed; Ctrl-C still interrupts) and always puts the
  terminal back on :meth:`~KeyboardControl.stop`; on other input it reads line by line.

Where the stream has a file descriptor, everything here reads it with ``os.read`` a byte at a time
and never through Python's buffer: nothing reads ahead, so one piped input can answer a
confirmation, drive the keys and then answer a question, each in turn. On a terminal,
:func:`confirm` and :func:`ask` first discard what was typed before the question (a key pressed
during the run must not answer it).
"""

from __future__ import annotations

import atexit
import io
import os
import select
import sys
import threading
from collections.abc import Callable, Sequence
from typing import TextIO

from npmo.quoting import shown

try:
    import termios
except ImportError:  # not POSIX: no cbreak mode, line by line only
    termios = None  # type: ignore[assignment]

ESC = "\x1b"
_POLL_S = 0.05  # how often the reader thread checks whether it was stopped
_ESCAPE_SEQUENCE_S = 0.03  # bytes following Esc this soon are an escape sequence (an arrow key), not Esc
HELP = "keys: p pause, r resume, a (or q, Esc) abort, ? help; Ctrl-C interrupts"


# ---------------------------------------------------------------------------------------------
# Reading without read-ahead


def _fd_of(stream) -> int | None:
    """The stream's file descriptor, or None (a StringIO)."""
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return None


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, OSError, ValueError):
        return False


def _read_line(stream) -> str | None:
    """One line without its newline; None at end of input (with nothing read)."""
    fd = _fd_of(stream)
    if fd is None:
        line = stream.readline()
        return None if line == "" else line.rstrip("\r\n")
    data = bytearray()
    while True:
        byte = os.read(fd, 1)
        if not byte:
            return data.decode("utf-8", "replace") if data else None
        if byte == b"\n":
            return data.decode("utf-8", "replace").rstrip("\r")
        data += byte


def _discard_typeahead(stream) -> None:
    """Drop what was typed on a terminal but not yet read."""
    fd = _fd_of(stream)
    if termios is not None and fd is not None and _is_tty(stream):
        try:
            termios.tcflush(fd, termios.TCIFLUSH)
        except termios.error:
            pass


def _say(output: TextIO, text: str, end: str = "\n") -> None:
    output.write(text + end)
    output.flush()


# ---------------------------------------------------------------------------------------------
# Questions


def confirm(prompt_lines: Sequence[str], word: str, input_stream: TextIO | None = None,
            output_stream: TextIO | None = None, *, assume_yes: bool = False) -> bool:
    """Print ``prompt_lines`` (what will happen) and return True only if the operator types ``word``.

    The answer must be exactly ``word`` (surrounding spaces aside, case counts). An empty line,
    any other text, end of input or Ctrl-C refuses. ``assume_yes`` (the caller's explicit
    ``--yes``) confirms without reading; it is never implied by input that is not a terminal."""
    if not word.strip() or word != word.strip():
        raise ValueError(f"the confirmation word must be a non-empty word without surrounding spaces, got {word!r}")
    inp = sys.stdin if input_stream is None else input_stream
    out = sys.stdout if output_stream is None else output_stream
    for line in prompt_lines:
        _say(out, line)
    if assume_yes:
        _say(out, f"confirmed without asking (assume yes): as if '{word}' was typed")
        return True
    _discard_typeahead(inp)
    _say(out, f"Type '{word}' and Enter to go on (anything else cancels): ", end="")
    answer = _answer(inp, out)
    if answer is None:
        _say(out, "cancelled: no answer")
        return False
    if answer.strip() != word:
        _say(out, f"cancelled: {shown(answer.strip())} is not '{word}'" if answer.strip() else "cancelled")
        return False
    return True


def ask(prompt: str, choices: Sequence[str], input_stream: TextIO | None = None,
        output_stream: TextIO | None = None, *, attempts: int = 3) -> str | None:
    """Ask ``prompt [a/b]`` until the operator types one of ``choices`` exactly; return it.

    Another answer asks again, at most ``attempts`` times in all. None: no choice was made (end
    of input, Ctrl-C, or every attempt answered otherwise); callers take None as the safe way out."""
    if not choices or any(not c.strip() or c != c.strip() for c in choices):
        raise ValueError(f"choices must be non-empty words, got {list(choices)!r}")
    inp = sys.stdin if input_stream is None else input_stream
    out = sys.stdout if output_stream is None else output_stream
    _discard_typeahead(inp)
    for _ in range(max(1, attempts)):
        _say(out, f"{prompt} [{'/'.join(choices)}]: ", end="")
        answer = _answer(inp, out)
        if answer is None:
            _say(out, "no answer")
            return None
        if answer.strip() in choices:
            return answer.strip()
        _say(out, f"{shown(answer.strip())}: please type one of {', '.join(choices)}")
    _say(out, "no valid answer")
    return None


def _answer(inp, out) -> str | None:
    """A line of the operator's answer (None: end of input or Ctrl-C); echoed when not typed on a terminal."""
    try:
        answer = _read_line(inp)
    except KeyboardInterrupt:
        _say(out, "")
        return None
    if answer is not None and not _is_tty(inp):
        _say(out, answer)  # piped input is not echoed: show what was read in the log
    elif answer is None:
        _say(out, "")
    return answer


# ---------------------------------------------------------------------------------------------
# Keys while running


class KeyboardControl:
    """Single keys -> ``on_pause`` / ``on_resume`` / ``on_abort``, read on a daemon thread.

    The callbacks run on the reader thread, one at a time, after the key's acknowledgement line
    is printed: they must be thread-safe (``RearrangementCycle.request_pause``, ``resume`` and
    ``request_abort`` are) and return quickly; one that raises is reported and the keys go on.
    After an abort, pause and resume keys are ignored.

    On a terminal the reader puts it in cbreak mode from :meth:`start` until :meth:`stop` (or the
    ``with`` block's end, exception or not, or the interpreter's exit), which restore the
    settings found at start. On other input (a pipe, a file, a StringIO) each line is one key:
    its first character, or a word (pause, resume, abort, quit, help). End of input ends the reader.
    """

    KEYS: dict[str, str] = {"p": "pause", "r": "resume", "a": "abort", "q": "abort", ESC: "abort",
                            "?": "help", "h": "help"}
    WORDS: dict[str, str] = {"pause": "pause", "resume": "resume", "abort": "abort", "quit": "abort", "help": "help",
                             "esc": "abort"}

    def __init__(self, on_pause: Callable[[], None], on_resume: Callable[[], None], on_abort: Callable[[], None],
                 input_stream: TextIO | None = None, output_stream: TextIO | None = None):
        self._callbacks = {"pause": on_pause, "resume": on_resume, "abort": on_abort}
        self._input = sys.stdin if input_stream is None else input_stream
        self._output = sys.stdout if output_stream is None else output_stream
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved_tty: list | None = None  # the terminal's settings before cbreak
        self._tty_lock = threading.Lock()
        self._out_lock = threading.Lock()
        self.aborted = False
        self.cbreak = False  # whether the terminal was put in cbreak mode

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> KeyboardControl:
        if self._thread is not None:
            raise RuntimeError("KeyboardControl already started")
        self._stop.clear()
        fd = _fd_of(self._input)
        self._enter_cbreak(fd)
        try:
            self._say(HELP)
            self._thread = threading.Thread(target=self._run, args=(fd,), name="npmo-keyboard", daemon=True)
            self._thread.start()
        except BaseException:
            self._restore_tty()
            raise
        return self

    def stop(self, timeout: float = 1.0) -> None:
        """Stop reading and restore the terminal (idempotent)."""
        self._stop.set()
        try:
            thread = self._thread
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout)
        finally:
            self._restore_tty()

    def __enter__(self) -> KeyboardControl:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- the terminal -------------------------------------------------------------------------
    def _enter_cbreak(self, fd: int | None) -> None:
        if termios is None or fd is None or not _is_tty(self._input):
            return
        try:
            saved = termios.tcgetattr(fd)
            mode = termios.tcgetattr(fd)
            mode[3] &= ~(termios.ICANON | termios.ECHO)  # lflags: keys one by one, not echoed; ISIG kept (Ctrl-C)
            mode[6][termios.VMIN] = 1
            mode[6][termios.VTIME] = 0
            with self._tty_lock:
                self._saved_tty = saved
                atexit.register(self._restore_tty)
                termios.tcsetattr(fd, termios.TCSANOW, mode)
            self.cbreak = True
        except termios.error as exc:  # e.g. a background job: read lines instead
            self._restore_tty()
            self._say(f"keyboard: terminal mode unchanged ({exc}); type a key and Enter")

    def _restore_tty(self) -> None:
        with self._tty_lock:
            saved, self._saved_tty = self._saved_tty, None
            if saved is None:
                return
            atexit.unregister(self._restore_tty)
            fd = _fd_of(self._input)
            if fd is not None:
                try:
                    termios.tcsetattr(fd, termios.TCSADRAIN, saved)
                except termios.error:
                    pass  # the terminal is gone
            self.cbreak = False

    # -- the reader thread --------------------------------------------------------------------
    def _run(self, fd: int | None) -> None:
        try:
            if fd is None:
                self._read_stream_lines()
            elif self.cbreak:
                self._read_keys(fd)
            else:
                self._read_fd_lines(fd)
        except Exception as exc:  # noqa: BLE001 - a reader failure must not pass silently
            self._say(f"keyboard: stopped reading keys ({type(exc).__name__}: {exc}); Ctrl-C still interrupts")
        finally:
            if self.cbreak:
                self._restore_tty()  # the reader is gone: give the terminal back now

    def _ready(self, fd: int, timeout: float) -> bool:
        return bool(select.select([fd], [], [], timeout)[0])

    def _read_keys(self, fd: int) -> None:
        """cbreak: one byte per key; Esc alone aborts, an escape sequence (an arrow key) is unknown."""
        while not self._stop.is_set():
            if not self._ready(fd, _POLL_S):
                continue
            byte = os.read(fd, 1)
            if not byte:
                return self._input_closed()
            if byte == ESC.encode() or byte[0] >= 0x80:
                rest = self._drain(fd)
                if rest:
                    self._say(f"unknown key {shown((byte + rest).decode('utf-8', 'replace'))}; {HELP}")
                    continue
            self._key(byte.decode("latin-1"))

    def _drain(self, fd: int) -> bytes:
        """The bytes that follow at once (the rest of an escape sequence or a UTF-8 character)."""
        rest = bytearray()
        while len(rest) < 16 and self._ready(fd, _ESCAPE_SEQUENCE_S):
            more = os.read(fd, 1)
            if not more:
                break
            rest += more
        return bytes(rest)

    def _read_fd_lines(self, fd: int) -> None:
        line = bytearray()
        while not self._stop.is_set():
            if not self._ready(fd, _POLL_S):
                continue
            byte = os.read(fd, 1)
            if not byte:
                if line.strip():
                    self._line(line.decode("utf-8", "replace"))
                return self._input_closed()
            if byte == b"\n":
                self._line(line.decode("utf-8", "replace"))
                line.clear()
            else:
                line += byte

    def _read_stream_lines(self) -> None:
        while not self._stop.is_set():
            text = self._input.readline()
            if text == "":
                return self._input_closed()
            if not self._stop.is_set():
                self._line(text)

    def _input_closed(self) -> None:
        if not self._stop.is_set():
            self._say("keyboard: input closed; keys are no longer read (Ctrl-C still interrupts)")

    # -- keys ---------------------------------------------------------------------------------
    def _line(self, text: str) -> None:
        word = text.strip()
        if not word:
            return
        action = self.WORDS.get(word.lower()) or (self.KEYS.get(word.lower()) if len(word) == 1 else None)
        self._dispatch(action, word)

    def _key(self, key: str) -> None:
        if key in ("\n", "\r", " "):
            return
        self._dispatch(self.KEYS.get(key.lower()), key)

    def _dispatch(self, action: str | None, key: str) -> None:
        if self._stop.is_set():
            return
        shown = "Esc" if key == ESC else repr(key)
        if action is None:
            self._say(f"unknown key {shown}; {HELP}")
            return
        if action == "help":
            self._say(HELP)
            return
        if self.aborted:
            self._say(f"{shown}: already aborting" if action == "abort" else f"{shown}: ignored: the session is aborting")
            return
        self._say({"pause": f"{shown}: pause: the arm finishes the move under way, then holds (r resumes)",
                   "resume": f"{shown}: resume",
                   "abort": f"{shown}: abort: stopping the arm"}[action])
        self.aborted = action == "abort"
        try:
            self._callbacks[action]()
        except Exception as exc:  # noqa: BLE001 - report and keep reading keys
            self._say(f"keyboard: {action} failed: {type(exc).__name__}: {exc}")

    def _say(self, text: str) -> None:
        with self._out_lock:
            try:
                _say(self._output, text)
            except (OSError, ValueError):
                pass  # the output is closed; keys still work
