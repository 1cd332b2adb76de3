"""YAML scenarios: the human-readable instance format operators write by hand.

A file holds one scenario (a mapping) or several (a mapping with the single key ``scenarios``,
a list of scenario mappings). Example::

    # A 64 x 64 grid of 4.5 mm cells; x is the row, y the column (grid-world.md).
    grid_size: 64            # cells per side                (optional, default 64)
    cell_size: 0.0045        # metres per cell               (optional, default 0.0045)
    walls:                   # wall cells                    (optional, default none)
      - [10, 20]                       # one cell [x, y]
      - {from: [30, 0], to: [30, 15]}  # a rectangle of cells, both corners inclusive
    objects:                 # at least one
      - name: box1           # unique; how logs and operators call the object
        rect: [4, 3]         # shape: local cells a in 0..3, b in 0..2
        initial: [12, 12, 0] # pose [x, y, r]: cell and rotation bin r in 0..23 (r * 15 degrees)
        target: [40, 50, 0]
        color: red           # optional: a palette name, "#rrggbb" or [r, g, b] (default: the palette's)
      - name: ell
        cells: [[0, 0], [1, 0], [2, 0], [2, 1]]   # shape as a list of local cells [a, b]
        initial: [20, 40, 6]
        target: [50, 10, 0]
    expert_actions:          # optional: an expert's moves, [object name, primitive]
      - [box1, astar]        # primitive: up, down, left, right, astar (or its code 0..4)

Several scenarios::

    scenarios:
      - objects: [...]
      - grid_size: 32
        objects: [...]

Rules. An object has ``name``, exactly one of ``rect: [W, H]`` and ``cells: [[a, b], ...]``,
``initial`` and ``target``; optionally ``slot`` (its slot in a SceneMover file; give it for every
object or for none) and ``color`` (what the wrist camera sees: a name of ``colors.NAMED_COLORS``,
``"#rrggbb"``, quoted, as YAML reads ``#`` as a comment, or ``[r, g, b]`` of integers 0..255; an
object without one takes the default palette's colour for its place in the list). A name YAML reads as an integer (``name: 7``) is the string ``"7"``;
a name is the object's label in every message and status line: at most 64 characters of printable
text (no newline, tab or escape code), else the file is refused. The file itself is a regular file of
at most 64 MB whose aliases expand to at most ``npmo.schema.load_bounded``'s bound.
The pose's cell is the middle of the shape's bounding box, floored, as in grid-world.md. Every key is checked: an unknown or repeated key is an error, never ignored, and
so is a wrong type, a non-integer pose, a footprint outside the grid, on a wall or over another
object (within the initial or within the target layout). Each error is one line,
``file: instance k: object "name": what is wrong``; a file's every mistake of structure (type, key,
range: ``scenario_schema``) is reported at once, then each instance's first of geometry.

Writing (:func:`write_scenario`) produces this layout: a shape that is a full rectangle from
``(0, 0)`` is written as ``rect`` (so the order of its cells is not kept; footprints depend only
on the set), any other as ``cells``; walls as a list of cells in their order; names always
double-quoted; ``color`` only for an object whose colour is not the default palette's for its
place (by its palette name where it has one, else ``"#rrggbb"``), so reading back gives the same
colours.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from npmo.schema import InputRefused, load_bounded, shown

from .colors import DEFAULT_PALETTE, NAMED_COLORS, Rgb, parse_color
from .instance_errors import (
    PRIMITIVE_NAMES,
    InstanceFileError,
    as_problem_list,
    problem_with_labels,
    read_bytes,
    write_new_file,
)
from .problem import Problem
from .scenario_schema import ObjectEntry, Scenario, ScenarioList, WallRect, label, name_problem, structure_errors

__all__ = ["read_scenario", "write_scenario", "InstanceFileError"]

_BaseDumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_LINE_WIDTH = 100
_Cell = tuple[int, int]
# A scenario file's text: more than a settings file's (npmo.schema.MAX_YAML_BYTES), as `npmo generate
# --count` writes files of thousands of instances (about 4 kB an instance of 25 objects).
MAX_SCENARIO_BYTES = 64_000_000


# -- reading -------------------------------------------------------------------------------------


def read_scenario(path: str | Path) -> list[Problem]:
    """The scenarios of a YAML file, as :class:`Problem` values (see the module doc)."""
    doc = _parse(path, read_bytes(path, MAX_SCENARIO_BYTES))
    scenarios, errors = _structure(path, doc)
    problems = []
    for k, scenario in scenarios:
        try:
            problems.append(_problem(path, k, scenario))
        except InstanceFileError as exc:
            errors.append(exc)
    if errors:
        raise InstanceFileError.all_of(sorted(errors, key=lambda e: -1 if e.instance is None else e.instance))
    return problems


def _parse(path: str | Path, data: bytes) -> Any:
    if not data.strip():
        raise InstanceFileError(path, "empty file (no scenario)")
    try:
        return load_bounded(data, MAX_SCENARIO_BYTES)
    except InputRefused as exc:
        raise InstanceFileError(path, str(exc)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        what = exc.problem or exc.context or "malformed"
        raise InstanceFileError(path, f"not valid YAML: {what}{where}") from None
    except yaml.YAMLError as exc:
        raise InstanceFileError(path, f"not valid YAML: {exc}") from None
    except RecursionError:
        raise InstanceFileError(path, "not valid YAML: nested too deeply") from None


def _structure(path: str | Path, doc: Any) -> tuple[list[tuple[int, Scenario]], list[InstanceFileError]]:
    """The file's scenarios that the schema accepts, numbered, and an error for each mistake."""
    if doc is None:
        raise InstanceFileError(path, "empty file (no scenario)")
    if not isinstance(doc, dict):
        raise InstanceFileError(path, "expected a mapping (one scenario, or 'scenarios: [...]'), got "
                                      f"{'a list' if isinstance(doc, list) else shown(doc)}")
    listed = "scenarios" in doc
    try:
        if listed:
            return list(enumerate(ScenarioList.model_validate(doc).scenarios)), []
        return [(0, Scenario.model_validate(doc))], []
    except ValidationError as exc:
        errors = structure_errors(path, exc, doc, listed)
    items = doc["scenarios"] if listed and isinstance(doc["scenarios"], list) else []
    failed = {e.instance for e in errors}
    return [(k, Scenario.model_validate(s)) for k, s in enumerate(items) if k not in failed], errors


def _problem(path: str | Path, k: int, sc: Scenario) -> Problem:
    """The checks that need the grid, then the :class:`Problem` (whose own checks name the object)."""
    m = sc.grid_size
    walls: list[_Cell] = []
    for j, item in enumerate(sc.walls or ()):
        walls += _wall_cells(path, k, f"walls[{j}]", item, m)
        if len(walls) > WALL_CELLS_PER_GRID_CELL * m * m:  # overlapping rectangles, listed over and over
            raise InstanceFileError(path, f"the walls list more than {WALL_CELLS_PER_GRID_CELL * m * m} cells, "
                                          f"{WALL_CELLS_PER_GRID_CELL} for each cell of the {m} x {m} grid "
                                          "(rectangles overlapping over and over)", instance=k, obj=f"walls[{j}]")
    names: list[str] = []
    for j, ob in enumerate(sc.objects):
        if ob.rect is not None and not all(1 <= side <= 2 * m for side in ob.rect):
            raise InstanceFileError(path, f"'rect': {ob.rect[0]} x {ob.rect[1]} cannot fit the {m} x {m} grid "
                                          f"(sides 1..{2 * m})", instance=k, obj=label(ob.name))
        if ob.name in names:
            raise InstanceFileError(path, f"name used by an earlier object too (objects[{j}])", instance=k,
                                    obj=label(ob.name))
        names.append(ob.name)
    labels = tuple(label(name) for name in names)
    slots = _slots(path, k, sc.objects, labels)
    return problem_with_labels(
        path,
        k,
        labels,
        shapes=tuple(_shape(ob) for ob in sc.objects),
        initial=tuple(tuple(ob.initial) for ob in sc.objects),
        target=tuple(tuple(ob.target) for ob in sc.objects),
        walls=tuple(walls),
        grid_size=m,
        cell_size=sc.cell_size,
        names=tuple(names),
        slots=slots,
        expert_actions=tuple(_actions(path, k, sc.expert_actions or (), names)),
        colors=tuple(None if ob.color is None else parse_color(ob.color) for ob in sc.objects),
    )


WALL_CELLS_PER_GRID_CELL = 4  # wall entries may overlap, but not cover the grid more than this many times


def _wall_cells(path: str | Path, k: int, where: str, item: list[int] | WallRect, m: int) -> list[_Cell]:
    """The cells of one wall entry: a cell, or a rectangle's, both corners inclusive."""
    if not isinstance(item, WallRect):
        x, y = item
        if not (0 <= x < m and 0 <= y < m):
            raise InstanceFileError(path, f"wall cell ({x}, {y}) outside the {m} x {m} grid", instance=k, obj=where)
        return [(x, y)]
    for corner in (item.from_, item.to):
        if not (0 <= corner[0] < m and 0 <= corner[1] < m):
            raise InstanceFileError(path, f"wall rectangle corner {corner} outside the {m} x {m} grid", instance=k,
                                    obj=where)
    (x0, y0), (x1, y1) = item.from_, item.to
    return [(x, y) for x in range(min(x0, x1), max(x0, x1) + 1) for y in range(min(y0, y1), max(y0, y1) + 1)]


def _shape(ob: ObjectEntry) -> tuple[_Cell, ...]:
    if ob.rect is not None:
        w, h = ob.rect
        return tuple((a, b) for a in range(w) for b in range(h))
    return tuple((a, b) for a, b in ob.cells or ())


def _slots(path: str | Path, k: int, objects: list[ObjectEntry], labels: tuple[str, ...]) -> tuple[int, ...]:
    """The objects' slots: every object's or none (then ``()``), no slot twice."""
    slots = [ob.slot for ob in objects]
    if all(s is None for s in slots):
        return ()
    if None in slots:
        raise InstanceFileError(path, "has no 'slot', but other objects do (give every object a slot or none)",
                                instance=k, obj=labels[slots.index(None)])
    for j, s in enumerate(slots):
        if slots.index(s) != j:
            raise InstanceFileError(path, f"slot {s} is taken by {labels[slots.index(s)]} already", instance=k,
                                    obj=labels[j])
    return tuple(s for s in slots if s is not None)


def _actions(path: str | Path, k: int, items: Sequence[list[str | int]], names: list[str]) -> list[tuple[int, int]]:
    """``[object name, primitive]`` items as (object index, primitive code)."""
    index = {n: i for i, n in enumerate(names)}
    out = []
    for j, (name, prim) in enumerate(items):
        name = str(name) if isinstance(name, int) else name
        if name not in index:
            raise InstanceFileError(path, f"names no object: {shown(name)}", instance=k, obj=f"expert_actions[{j}]")
        if isinstance(prim, str) and prim in PRIMITIVE_NAMES:
            code = PRIMITIVE_NAMES.index(prim)
        elif isinstance(prim, int) and 0 <= prim < len(PRIMITIVE_NAMES):
            code = prim
        else:
            raise InstanceFileError(path, f"unknown primitive {shown(prim)} (one of {', '.join(PRIMITIVE_NAMES)} or 0..4)",
                                    instance=k, obj=label(name))
        out.append((index[name], code))
    return out


# -- writing -------------------------------------------------------------------------------------


def _scalar(value, *, quoted: bool = False) -> str:
    text = yaml.dump(
        value,
        Dumper=_BaseDumper,
        default_style='"' if quoted else None,
        allow_unicode=True,
        width=1 << 30,
        explicit_end=False,
    )
    text = text.removesuffix("\n").removesuffix("\n...")
    if "\n" in text:
        raise AssertionError(f"multi-line YAML scalar for {value!r}")
    return text


def _flow_list(items: list[str], indent: int) -> str:
    """``[a, b, ...]`` wrapped at item boundaries, continuation lines indented by ``indent``."""
    if not items:
        return "[]"
    lines, line = [], "["
    for i, item in enumerate(items):
        piece = item + ("]" if i == len(items) - 1 else ",")
        if line == "[":
            line += piece
        elif len(line) + 1 + len(piece) > _LINE_WIDTH - indent:
            lines.append(line)
            line = piece
        else:
            line += " " + piece
    lines.append(line)
    return ("\n" + " " * indent).join(lines)


def _pair(a: int, b: int) -> str:
    return f"[{int(a)}, {int(b)}]"


def _shape_entry(shape) -> tuple[str, str]:
    cells = [(int(a), int(b)) for a, b in shape]
    w = max(a for a, _ in cells) + 1
    h = max(b for _, b in cells) + 1
    if min(a for a, _ in cells) == 0 and min(b for _, b in cells) == 0 and len(cells) == w * h and len(set(cells)) == w * h:
        return "rect", _pair(w, h)
    return "cells", _flow_list([_pair(a, b) for a, b in cells], 8)


_COLOR_NAMES: dict[Rgb, str] = {rgb: name for name, rgb in reversed(NAMED_COLORS.items())}


def _color_value(rgb: Rgb) -> str:
    """A colour as the file writes it: its palette name where it has one, else ``"#rrggbb"``."""
    key = (int(rgb[0]), int(rgb[1]), int(rgb[2]))
    name = _COLOR_NAMES.get(key)
    text = name if name is not None else "#{:02x}{:02x}{:02x}".format(*key)
    return _scalar(text, quoted=True)


def _scenario_lines(p: Problem) -> list[str]:
    n = p.num_objects
    lines = [
        f"grid_size: {int(p.grid_size)}",
        f"cell_size: {_scalar(p.cell_size)}",
        "walls: " + _flow_list([_pair(x, y) for x, y in p.walls], 4),
        "objects:",
    ]
    write_slots = tuple(p.slots) != tuple(range(n))
    for i in range(n):
        key, value = _shape_entry(p.shapes[i])
        lines.append(f"  - name: {_scalar(str(p.names[i]), quoted=True)}")
        if write_slots:
            lines.append(f"    slot: {int(p.slots[i])}")
        lines.append(f"    {key}: {value}")
        lines.append("    initial: [{}, {}, {}]".format(*(int(v) for v in p.initial[i])))
        lines.append("    target: [{}, {}, {}]".format(*(int(v) for v in p.target[i])))
        rgb = p.colors[i]
        if rgb is not None and tuple(rgb) != DEFAULT_PALETTE[i % len(DEFAULT_PALETTE)]:
            lines.append(f"    color: {_color_value(rgb)}")
    if p.expert_actions:
        lines.append("expert_actions:")
        for o, prim in p.expert_actions:
            lines.append(f"  - [{_scalar(str(p.names[o]), quoted=True)}, {PRIMITIVE_NAMES[prim]}]")
    return "\n".join(lines).split("\n")


def dumps_scenarios(problems, path: str | Path = "<text>") -> str:
    """The YAML text :func:`write_scenario` writes for ``problems`` (a list of Problem, or one);
    :class:`InstanceFileError` for a name the reader would refuse (too long, a control character)."""
    items = as_problem_list(path, problems)
    for k, p in enumerate(items):
        for i, name in enumerate(p.names):
            reason = name_problem(str(name))
            if reason:
                raise InstanceFileError(path, f"'name': {reason}", instance=k, obj=f"objects[{i}]")
    header = "# npmo scenario (policies/scenario_yaml.py): poses [x, y, r], x the row, y the column, r in 0..23\n"
    if len(items) == 1:
        return header + "\n".join(_scenario_lines(items[0])) + "\n"
    out = [header.rstrip("\n"), "scenarios:"]
    for p in items:
        body = _scenario_lines(p)
        out.append("  - " + body[0])
        out.extend("    " + line for line in body[1:])
    return "\n".join(out) + "\n"


def write_scenario(path: str | Path, problems, *, overwrite: bool = False) -> None:
    """Write ``problems`` (a list of :class:`Problem`, or one) as a YAML scenario file.

    One problem gives a single scenario mapping, several a ``scenarios:`` list. An existing file
    is replaced only with ``overwrite=True``; otherwise :class:`InstanceFileError`.
    """
    items = as_problem_list(path, problems)
    write_new_file(path, dumps_scenarios(items, path).encode("utf-8"), overwrite=overwrite)
