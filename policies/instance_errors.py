"""The error the instance-file readers and writers raise, and the helpers they share.

:class:`InstanceFileError` is a :class:`~npmo.policies.problem.ProblemError` whose message is one
line: ``<file>: instance <k>: <object>: <what is wrong>`` (the instance and object parts where they
apply), or one such line per problem where a reader reports several at once. Both readers
(``scenemover_io``, ``scenario_yaml``) import it from here, and ``instance_files`` re-exports it,
so no module imports another in a circle.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from npmo.atomic import write_new_bytes
from npmo.schema import InputRefused, read_capped

from .problem import Problem, ProblemError

PRIMITIVE_NAMES: tuple[str, ...] = ("up", "down", "left", "right", "astar")


class InstanceFileError(ProblemError):
    """An instance file (SceneMover pickle, YAML scenario) is malformed or cannot be read/written.

    The message is a single line naming the file and, where they apply, the instance index and
    the object (slot or name); an error for several problems (:meth:`all_of`) has one such line
    each, in ``lines``.
    """

    def __init__(self, path, message: str, *, instance: int | None = None, obj: str | None = None) -> None:
        parts = [str(path)]
        if instance is not None:
            parts.append(f"instance {instance}")
        if obj is not None:
            parts.append(obj)
        parts.append(message)
        text = ": ".join(parts)
        text = " ".join(text.splitlines()) if ("\n" in text or "\r" in text) else text
        super().__init__(text)
        self.path = str(path)
        self.instance = instance
        self.obj = obj
        self.lines = [text]

    @classmethod
    def all_of(cls, errors: Sequence["InstanceFileError"]) -> "InstanceFileError":
        """One error for a file's several problems: their lines joined, one line each (the instance
        and object of the first)."""
        first, *rest = errors
        if not rest:
            return first
        combined = cls(first.path, "", instance=first.instance, obj=first.obj)
        combined.lines = [line for e in errors for line in e.lines]
        ProblemError.__init__(combined, "\n".join(combined.lines))
        return combined


def problem_with_labels(path, instance: int, labels: tuple[str, ...], **fields) -> Problem:
    """Build a :class:`Problem`, reporting its errors with the file, instance and object labels.

    ``Problem`` names an object by its name in its messages. To report ``object "box3"`` (YAML) or
    ``slot 3`` (pickle) instead, the problem is first validated with ``labels`` as the names; the
    real names (``fields["names"]``) are put in afterwards.
    """
    names = fields.pop("names")
    try:
        Problem(names=labels, **fields)
        return Problem(names=names, **fields)
    except ProblemError as exc:
        message = str(exc)
        obj = None
        for label in sorted(labels, key=len, reverse=True):
            if message.startswith(label + ": "):
                obj, message = label, message[len(label) + 2 :]
                break
        raise InstanceFileError(path, message, instance=instance, obj=obj) from None
    except (TypeError, ValueError, KeyError, IndexError) as exc:  # defensive: malformed input that slipped through
        raise InstanceFileError(path, f"malformed instance ({type(exc).__name__}: {exc})", instance=instance) from None


def as_problem_list(path, problems) -> list[Problem]:
    """``problems`` as a non-empty list of :class:`Problem` (a single Problem is accepted too)."""
    if isinstance(problems, Problem):
        return [problems]
    try:
        items = list(problems)
    except TypeError:
        raise InstanceFileError(path, f"expected a list of Problem, got {type(problems).__name__}") from None
    if not items:
        raise InstanceFileError(path, "no problems to write (an instance file holds at least one)")
    for k, p in enumerate(items):
        if not isinstance(p, Problem):
            raise InstanceFileError(path, f"expected a Problem, got {type(p).__name__}", instance=k)
    return items


def write_new_file(path, data: bytes, *, overwrite: bool) -> None:
    """Write ``data`` to ``path``; without ``overwrite`` an existing file is never touched.

    The bytes go to a temporary file linked into place (:func:`npmo.atomic.write_new`), so even a
    file that appears between a check and the write is not clobbered, and a failed write leaves none. With ``overwrite`` the bytes go to a temporary file next
    to the target that then replaces it, so a failed write leaves the old file intact.
    """
    target = Path(path)
    try:
        if not overwrite:
            write_new_bytes(target, data)  # whole or not at all, never over a file that appeared meanwhile
            return
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, target)
        finally:
            if tmp.exists():
                tmp.unlink()
    except FileExistsError:
        raise InstanceFileError(path, "exists already; not overwritten (pass overwrite=True to replace it)") from None
    except IsADirectoryError:
        raise InstanceFileError(path, "is a directory") from None
    except OSError as exc:
        raise InstanceFileError(path, f"cannot write: {exc.strerror or exc}") from None


def read_bytes(path, max_bytes: int | None = None) -> bytes:
    """The bytes of the regular file ``path`` (at most ``max_bytes``; None: any size); a FIFO, a
    device or a larger file is refused before reading."""
    try:
        return read_capped(path, max_bytes)
    except InputRefused as exc:
        raise InstanceFileError(path, str(exc)) from None
    except FileNotFoundError:
        raise InstanceFileError(path, "no such file") from None
    except IsADirectoryError:
        raise InstanceFileError(path, "is a directory, not an instance file") from None
    except OSError as exc:
        raise InstanceFileError(path, f"cannot read: {exc.strerror or exc}") from None
