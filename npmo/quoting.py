"""One bounded way to quote a value a file or the command line gave in a message.

:func:`shown` is ``repr`` within bounds: however large the value (a 2 MB string, a list of a
million numbers) or the graph of YAML aliases behind it (a "billion laughs" document), it visits a
few hundred values and returns at most 80 characters, control characters escaped as ``repr``
writes them (``\\n``, ``\\x1b``), never raw. :func:`safe_name` prints a key or a name as it
stands where that is safe (short, printable), else as :func:`shown` quotes it.

Standard library only, so that every folder (drivers, the grid world) may import it cheaply;
``npmo.schema`` re-exports both.
"""

from __future__ import annotations

import itertools
import reprlib
from collections.abc import Callable
from typing import Any

_LONGEST_VALUE = 80  # characters of a value quoted in a message


class _Quote(reprlib.Repr):
    """``repr`` within bounds: 3 levels deep, 6 items of a list, a tuple, a set or a mapping
    (in its order: sorting would visit every key), 60 characters of a string (its control
    characters escaped, as ``repr`` writes them) and of anything else. It visits a few hundred
    values at most, however large the value or the graph of aliases behind it."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxtuple = self.maxlist = self.maxarray = self.maxdict = 6
        self.maxset = self.maxfrozenset = self.maxdeque = 6
        self.maxstring = self.maxother = 60
        self.maxlong = 40

    def repr_dict(self, x: Any, level: int) -> str:
        if not x:
            return "{}"
        if level <= 0:
            return "{" + self.fillvalue + "}"
        pieces = [f"{self.repr1(k, level - 1)}: {self.repr1(v, level - 1)}" for k, v in itertools.islice(x.items(), self.maxdict)]
        return "{" + ", ".join(pieces + ([self.fillvalue] if len(x) > self.maxdict else [])) + "}"

    def repr_set(self, x: Any, level: int) -> str:
        return self._items(x, level, "{", "}") if x else "set()"

    def repr_frozenset(self, x: Any, level: int) -> str:
        return self._items(x, level, "frozenset({", "})") if x else "frozenset()"

    def _items(self, x: Any, level: int, left: str, right: str) -> str:
        """A set's first items in its order (reprlib's own sorts them all first)."""
        if level <= 0:
            return left + self.fillvalue + right
        pieces = [self.repr1(v, level - 1) for v in itertools.islice(x, self.maxset)]
        return left + ", ".join(pieces + ([self.fillvalue] if len(x) > self.maxset else [])) + right

    def repr_int(self, x: Any, level: int) -> str:
        if x.bit_length() > 4 * self.maxlong:  # repr would compute every digit, or refuse past 4300
            return f"<an integer of {x.bit_length()} bits>"
        return str(super().repr_int(x, level))

    def repr_bytes(self, x: Any, level: int) -> str:
        text = repr(x[: self.maxstring])
        return text if len(x) <= self.maxstring else text[:-1] + self.fillvalue + text[-1]

    def repr_instance(self, x: Any, level: int) -> str:
        # A subclass of a plain type (an enum of strings, a mapping class) is quoted as that type
        # is: its own repr would expand it whole.
        if not isinstance(x, bool):
            for base in (str, int, bytes, dict, list, tuple, set, frozenset):
                if isinstance(x, base):
                    method: Callable[[Any, int], str] = getattr(self, f"repr_{base.__name__}")
                    return method(x, level)
        return str(super().repr_instance(x, level))


_QUOTE = _Quote()


def shown(value: Any) -> str:
    """A value as a message quotes it: its ``repr`` within bounds (:class:`_Quote`), at most 80
    characters, control characters escaped; quick for any value, an alias bomb included."""
    return cut(_QUOTE.repr(value), list_end=isinstance(value, list))


def safe_name(text: Any, longest: int = 64) -> str:
    """A key or name a file or the command line gave, as a message prints it: as it stands when it
    is a printable string of at most ``longest`` characters, else quoted by :func:`shown`."""
    if isinstance(text, str) and len(text) <= longest and text.isprintable():
        return text
    return shown(text)


def cut(text: str, list_end: bool = False) -> str:
    """``text`` cut short past a line's worth."""
    if len(text) <= _LONGEST_VALUE:
        return text
    return text[: _LONGEST_VALUE - 5] + (" ...]" if list_end else " ...")
