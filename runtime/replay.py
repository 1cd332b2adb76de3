"""Reading a recorded session back: :func:`read_session` (rerun file -> :class:`SessionLog`) and
:func:`format_session` (a headless text report).

The file is read with rerun's chunk API (``rerun.chunk.RrdReader``; rerun 0.41 has no
``rerun.dataframe`` and its DataFusion reader needs a package npmo does not install), keeping only
the entities the report needs (:mod:`npmo.runtime.recording` lists them). A session that died
mid-write may end in a half-written message, which rerun's reader refuses as a whole; the
complete messages before it are then read, and the log says it was cut short.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import struct
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from npmo.quoting import cut as cut_text

_CONTENTS = ["/session/**", "/cycle/**", "/action", "/timings/**"]
_TRANSITION = re.compile(r"^(\S+) -> (\S+): (.*)$", re.S)
_NOTABLE = ("RECOVER", "FAULT", "PAUSED")  # targets whose reason goes into the per-cycle line
# rerun 0.41's file framing: "RRF2", version, options (12 bytes), then messages of (kind u64, length u64) + payload.
_MAGIC = b"RRF2"
_FILE_HEADER = 12
_MESSAGE_HEADER = struct.Struct("<QQ")


class RecordingError(ValueError):
    """A file that is missing or is not a readable session recording; the message is one line naming it."""


@dataclass
class SessionLog:
    path: str
    session_info: dict | None = None  # None: the file holds no session information
    cycles: int = 0  # cycles started
    cycle_numbers: list[int] = field(default_factory=list)
    transitions: list[tuple[int | None, str, str, str]] = field(default_factory=list)  # (cycle, source, target, reason)
    actions: list[tuple[int | None, str]] = field(default_factory=list)  # (cycle, text)
    timings: dict[str, list[float]] = field(default_factory=dict)  # stage -> seconds, one per cycle logged
    outcome: str | None = None
    summary: dict | None = None
    complete: bool = False  # False: the file ends without a summary (crashed or interrupted)
    errors: list[str] = field(default_factory=list)  # what ended the session, when an exception did
    truncated: bool = False  # the file's last message was cut short; read up to the one before


def check_recording(path: str | os.PathLike) -> Path:
    """A quick look (no decoding): ``path`` is a file that starts as a rerun recording does."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a file")
    with open(p, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(f"{p}: not a rerun recording (it does not start with {_MAGIC.decode()})")
    return p


def read_session(path: str | os.PathLike) -> SessionLog:
    """Read the session recorded at ``path``; :class:`RecordingError` if it cannot."""
    p = check_recording(path)
    truncated = False
    try:
        batches = _read_batches(p)
    except (RuntimeError, ValueError, OSError) as exc:
        cut = _complete_prefix(p)
        if cut is None:
            raise RecordingError(f"{p}: not a readable rerun recording ({_reason(exc, p)})") from None
        batches = _read_prefix(p, cut)
        truncated = True
    try:
        log = _session_log(str(p), batches)
    except (ValueError, KeyError, TypeError) as exc:  # a rerun file with other contents at npmo's paths
        raise RecordingError(f"{p}: not an npmo session recording ({type(exc).__name__}: {cut_text(str(exc))})") from None
    except RecursionError:  # JSON at session/info nested past Python's stack: no session npmo wrote
        raise RecordingError(f"{p}: not an npmo session recording (its session JSON is nested too deeply)") from None
    if log.session_info is None:
        raise RecordingError(f"{p}: a rerun recording but not an npmo session (no session/info)")
    log.truncated = truncated
    return log


def format_session(log: SessionLog) -> str:
    """A readable report: the session, one line per cycle, the outcome and a timings table."""
    lines = [f"session {log.path}: " + (f"complete, outcome {log.outcome}" if log.complete else
             f"INCOMPLETE: the file ends without a summary after {_cycles(log.cycles)} (crashed or interrupted)")]
    if log.truncated:
        lines.append("  (its last message was cut short; read up to the one before)")
    for key, value in (log.session_info or {}).items():
        lines.append(f"  {key}: {_text(value)}")
    by_cycle: dict[int | None, list] = {}
    for t in log.transitions:
        by_cycle.setdefault(t[0], []).append(t)
    actions: dict[int | None, list[str]] = {}
    for cycle, text in log.actions:
        actions.setdefault(cycle, []).append(text)
    if None in by_cycle or None in actions:
        lines.append(f"before the first cycle: {_chain(by_cycle.get(None, []))}"
                     + "".join(f" | {a}" for a in actions.get(None, [])))
    numbers = sorted(set(log.cycle_numbers) | {c for c in by_cycle if c is not None} | {c for c in actions if c is not None})
    if numbers:
        width = max(5, len(str(numbers[-1])))
        lines.append(f"{'cycle':>{width}}  transitions | action")
        for c in numbers:
            line = f"{c:>{width}}  {_chain(by_cycle.get(c, [])) or '-'}"
            line += "".join(f" | {a}" for a in actions.get(c, [])) or " | no action"
            lines.append(line)
    for error in log.errors:
        lines.append(f"error: {error}")
    lines.append(f"outcome: {log.outcome if log.outcome is not None else 'none recorded'}")
    if log.summary:
        rest = {k: v for k, v in log.summary.items() if k != "outcome"}
        if rest:
            lines.append("summary: " + ", ".join(f"{k} {_text(v)}" for k, v in rest.items()))
    if log.timings:
        width = max(5, *(len(s) for s in log.timings))
        lines.append(f"{'stage':<{width}}  {'n':>4}  {'median':>9}  {'max':>9}")
        for stage, values in log.timings.items():
            lines.append(f"{stage:<{width}}  {len(values):>4}  {_seconds(statistics.median(values)):>9}  "
                         f"{_seconds(max(values)):>9}")
    return "\n".join(lines)


# -- reading -------------------------------------------------------------------------------------
def _read_batches(path: Path) -> list[tuple[str, object]]:
    """(entity path, arrow record batch) for every chunk of the entities the report reads."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest": every interrupted session has none
        reader = RrdReader(str(path))
        stream = reader.stream().filter(content=_CONTENTS)
        return [(chunk.entity_path, chunk.to_record_batch()) for chunk in stream]


def _complete_prefix(path: Path) -> int | None:
    """Where the last whole message ends, when the file ends in a cut-short one; else None."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            return None
        offset = _FILE_HEADER
        while True:
            f.seek(offset)
            head = f.read(_MESSAGE_HEADER.size)
            if len(head) < _MESSAGE_HEADER.size:
                break
            _kind, length = _MESSAGE_HEADER.unpack(head)
            if offset + _MESSAGE_HEADER.size + length > size:
                break
            offset += _MESSAGE_HEADER.size + length
    return offset if _FILE_HEADER < offset < size else None


def _read_prefix(path: Path, length: int) -> list[tuple[str, object]]:
    with tempfile.TemporaryDirectory(prefix="npmo-replay-") as tmp:
        copy = Path(tmp) / path.name
        with open(path, "rb") as src, open(copy, "wb") as dst:
            _copy_bytes(src, dst, length)
        try:
            return _read_batches(copy)
        except (RuntimeError, ValueError, OSError) as exc:
            raise RecordingError(f"{path}: not a readable rerun recording ({_reason(exc, copy)})") from None


def _copy_bytes(src, dst, length: int, block: int = 1 << 20) -> None:
    while length > 0:
        data = src.read(min(block, length))
        if not data:
            break
        dst.write(data)
        length -= len(data)


def _session_log(path: str, batches) -> SessionLog:
    rows = []  # (row id, entity, cycle, values) over all chunks, sorted into logging order below
    for entity, batch in batches:
        ids = batch.column(_field(batch, "rerun.controls.RowId", "control")).to_pylist()
        cycle_at = _field(batch, "cycle", "index")
        cycles = batch.column(cycle_at).to_pylist() if cycle_at is not None else [None] * batch.num_rows
        data = {f.name: batch.column(i).to_pylist() for i, f in enumerate(batch.schema)
                if (f.metadata or {}).get(b"rerun:kind") == b"data"}
        for r in range(batch.num_rows):
            rows.append((ids[r], entity, cycles[r], {k: _first(v[r]) for k, v in data.items()}))
    rows.sort(key=lambda row: row[0])
    log = SessionLog(path=path, session_info=None)
    seen_cycles: set[int] = set()
    for _id, entity, cycle, values in rows:
        if entity == "/session/info" and values.get("json") is not None:
            log.session_info = json.loads(values["json"])
        elif entity == "/session/summary" and values.get("json") is not None:
            log.summary = json.loads(values["json"])
        elif entity == "/session/cycle" and cycle is not None:
            seen_cycles.add(cycle)
        elif entity == "/session/error" and values.get("TextLog:text") is not None:
            log.errors.append(values["TextLog:text"])
        elif entity == "/cycle/transitions" and values.get("TextLog:text") is not None:
            text = str(values["TextLog:text"])
            m = _TRANSITION.match(text)
            log.transitions.append((cycle, m.group(1), m.group(2), m.group(3)) if m else (cycle, "?", "?", text))
        elif entity == "/action" and values.get("TextLog:text") is not None:
            log.actions.append((cycle, values["TextLog:text"]))
        elif entity.startswith("/timings/") and values.get("Scalars:scalars") is not None:
            log.timings.setdefault(entity[len("/timings/"):], []).append(float(values["Scalars:scalars"]))
    log.cycle_numbers = sorted(seen_cycles)
    log.cycles = len(seen_cycles)
    log.complete = log.summary is not None
    if log.summary is not None and log.summary.get("outcome") is not None:
        log.outcome = str(log.summary["outcome"])
    return log


def _field(batch, name: str, kind: str) -> int | None:
    for i, f in enumerate(batch.schema):
        if f.name == name and (f.metadata or {}).get(b"rerun:kind") == kind.encode():
            return i
    return None


def _first(cell):
    """A component cell is a list (a batch); the recorder logs one value per cell."""
    return cell[0] if isinstance(cell, list) and cell else None


def _reason(exc: BaseException, path: Path) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.replace(f"Failed to read RRD file at {path}: ", "")


# -- formatting ----------------------------------------------------------------------------------
def _chain(transitions) -> str:
    """``A -> B -> C`` while each starts where the last ended; reasons for RECOVER, FAULT, PAUSED."""
    out = ""
    last = None
    for _c, source, target, reason in transitions:
        if last is None:
            out += source
        elif source != last:
            out += f", {source}"
        out += f" -> {target}"
        if target in _NOTABLE:
            out += f" ({reason})"
        last = target
    return out


def _cycles(n: int) -> str:
    return f"{n} cycle" + ("" if n == 1 else "s")


def _seconds(s: float) -> str:
    return f"{s * 1e3:.1f} ms" if abs(s) < 1.0 else f"{s:.2f} s"


def _text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)
