"""A benchmark's finished episodes, one JSON line each, written as they finish.

The first line says what run the file belongs to (its *identity*: the benchmark and every option
that changes its results, the commit that ran it) and which shard of it; every further line is one
finished job, ``{"key": ..., "result": ...}``. An interrupted benchmark resumes from its journal
(only the jobs without a line run again), and the journals of shards run on different machines
merge into the result an unsharded run gives (``npmo bench merge``).

A run killed mid-line leaves its last line unfinished: resuming drops that line (its job runs
again); any other unreadable line is an error that names it. Lines are flushed to the operating
system as they are written, so a killed process loses at most the line it was writing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Any

from npmo.quoting import safe_name
from npmo.results import strict_json

if TYPE_CHECKING:
    from npmo.parallel import Engine

FORMAT = 1


class JournalError(Exception):
    """A journal that cannot be resumed or merged: another run's, unreadable, incomplete."""


def _normal(value: Any) -> Any:
    """``value`` as it reads back from strict JSON (tuples as lists, NaN and infinities as None, as
    every benchmark JSON writes them), so identities compare as written and a result is stored as
    its final JSON will hold it."""
    return json.loads(json.dumps(strict_json(value), allow_nan=False))


@dataclass(frozen=True)
class Shard:
    """Part ``index`` (1-based) of ``count``: the jobs whose position k has k % count == index - 1."""

    index: int = 1
    count: int = 1

    @classmethod
    def parse(cls, text: str) -> "Shard":
        head, sep, tail = text.partition("/")
        if not sep or not head.isdigit() or not tail.isdigit() or not 1 <= int(head) <= int(tail) <= 10_000:
            raise ValueError(f"--shard {text[:40]!r}: expected I/N with 1 <= I <= N (for example 2/4)")
        return cls(int(head), int(tail))

    def takes(self, position: int) -> bool:
        return position % self.count == self.index - 1

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


@dataclass
class Journal:
    """An open journal: ``done`` holds the results already in it, by key; ``append`` adds one."""

    path: str
    identity: dict
    shard: Shard
    done: dict[str, Any] = field(default_factory=dict)
    _file: IO[str] | None = None

    @classmethod
    def create(cls, path: str, identity: dict, shard: Shard = Shard()) -> "Journal":
        """A new journal at ``path`` (refused where the name exists: nothing is overwritten)."""
        identity = _normal(identity)
        try:
            handle = open(path, "x", encoding="utf-8")
        except FileExistsError:
            raise JournalError(f"{safe_name(path)} exists; resume it with --resume or choose another --json") from None
        journal = cls(path, identity, shard, {}, handle)
        journal._write({"npmo_journal": FORMAT, "identity": identity, "shard": str(shard)})
        return journal

    @classmethod
    def resume(cls, path: str, identity: dict, shard: Shard = Shard()) -> "Journal":
        """The journal at ``path``, reopened to append, after checking it is this run's (same
        identity and shard); an unfinished last line is cut off (its job runs again)."""
        identity = _normal(identity)
        if not os.path.isfile(path):
            raise JournalError(f"--resume: {safe_name(path)} does not exist (nothing to resume; run without --resume)")
        header, done, good_bytes = read(path, tolerate_torn_tail=True)
        _same_run(path, header["identity"], identity)
        if header.get("shard", "1/1") != str(shard):
            raise JournalError(f"{safe_name(path)} is shard {header.get('shard')} of its run, not {shard}; resume it with --shard {header.get('shard')}")
        with open(path, "r+", encoding="utf-8") as handle:
            handle.truncate(good_bytes)
        return cls(path, identity, shard, done, open(path, "a", encoding="utf-8"))

    def append(self, key: str, result: Any) -> None:
        if key in self.done:
            raise JournalError(f"{safe_name(self.path)}: job {key} finished twice")
        self.done[key] = result
        self._write({"key": key, "result": result})

    def _write(self, line: dict) -> None:
        assert self._file is not None, "journal is closed"
        self._file.write(json.dumps(line, allow_nan=False) + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "Journal":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


RESUME_HINT = "run it again with its own options, or start a new --json"


def _same_run(path: str, found: dict, wanted: dict, hint: str = RESUME_HINT) -> None:
    """JournalError naming the first option in which the journal's run differs from this one."""
    if found == wanted:
        return
    for key in sorted(set(found) | set(wanted)):
        if found.get(key) != wanted.get(key):
            was, now = json.dumps(found.get(key))[:60], json.dumps(wanted.get(key))[:60]
            why = " (its episodes would mix two versions of the code)" if key == "commit" else ""
            raise JournalError(f"{safe_name(path)} belongs to another run: {key} was {was}, now {now}{why}; {hint}")


def read(path: str, tolerate_torn_tail: bool = False) -> tuple[dict, dict[str, Any], int]:
    """(header, results by key, bytes up to the last whole line) of the journal at ``path``."""
    shown = safe_name(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except OSError as exc:
        raise JournalError(f"{shown}: cannot read ({exc.strerror})") from None
    lines = data.split(b"\n")
    header: dict | None = None
    done: dict[str, Any] = {}
    offset = 0
    for number, raw in enumerate(lines, start=1):
        last = number == len(lines)
        if last and raw == b"":
            break
        try:
            entry = json.loads(raw)
            if not isinstance(entry, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError, RecursionError):
            if last and tolerate_torn_tail and header is not None:
                break  # the line a killed run was writing
            raise JournalError(f"{shown}, line {number}: not a journal line (a JSON object)") from None
        if last and tolerate_torn_tail and header is not None:
            break  # whole JSON but no newline: the write did not finish; run it again
        if header is None:
            if entry.get("npmo_journal") != FORMAT or not isinstance(entry.get("identity"), dict):
                raise JournalError(f"{shown}: not an npmo benchmark journal (its first line names no run)")
            header = entry
        else:
            key = entry.get("key")
            if not isinstance(key, str) or "result" not in entry:
                raise JournalError(f"{shown}, line {number}: a journal line needs a key and a result")
            if key in done and done[key] != entry["result"]:
                raise JournalError(f"{shown}, line {number}: job {key} appears twice with different results")
            done[key] = entry["result"]
        offset += len(raw) + 1
    if header is None:
        raise JournalError(f"{shown}: empty (no header line)")
    return header, done, offset


def merge(paths: Iterable[str]) -> tuple[dict, dict[str, Any]]:
    """(identity, every result) of the shards' journals of one run: the same run in every file,
    and no job with two different results."""
    identity: dict | None = None
    first = ""
    done: dict[str, Any] = {}
    for path in paths:
        header, results, _ = read(path)
        if identity is None:
            identity, first = header["identity"], path
        else:
            _same_run(path, header["identity"], identity, f"merge only the shards of one run (compared with {safe_name(first)})")
        for key, result in results.items():
            if key in done and done[key] != result:
                raise JournalError(f"{safe_name(path)}: job {key} has another result in an earlier file")
            done[key] = result
    if identity is None:
        raise JournalError("no journals to merge")
    return identity, done


def run_with_journal(fn: Callable[[Any], Any], jobs: Sequence[tuple[str, Any]], engine: "Engine",
                     journal: Journal | None = None, shard: Shard = Shard(),
                     encode: Callable[[Any], Any] = lambda result: result,
                     progress: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Every ``(key, job)`` of this shard that ``journal`` does not hold yet, run on ``engine``
    (:func:`npmo.parallel.run_jobs`); each result, ``encode``d to JSON-ready data, is appended to
    the journal as it arrives. Returns the encoded results by key, the journal's earlier ones
    included, so that a resumed run assembles its output from exactly what an uninterrupted one
    would (callers build their output from this, never from the live objects)."""
    from npmo.parallel import run_jobs

    done: dict[str, Any] = dict(journal.done) if journal is not None else {}
    todo = [(key, job) for position, (key, job) in enumerate(jobs) if shard.takes(position) and key not in done]
    for index, result in run_jobs(fn, [job for _, job in todo], engine):
        key = todo[index][0]
        data = _normal(encode(result))
        if journal is not None:
            journal.append(key, data)
        done[key] = data
        if progress is not None:
            progress(key, result)
    return done


def require_all(keys: Sequence[str], done: dict[str, Any]) -> None:
    """JournalError unless every key has a result in ``done`` (a merge of too few shards, a run cut short)."""
    absent = [key for key in keys if key not in done]
    if absent:
        raise JournalError(f"{len(absent)} of {len(keys)} episodes have no result (the first: {absent[0]}); "
                           "run the missing shards or resume them")
