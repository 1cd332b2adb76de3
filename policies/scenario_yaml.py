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
object or for none). A name YAML reads as an integer (``name: 7``) is the string ``"7"``.
The pose's cell is the middle of the shape's bounding box, floored, as in grid-world.md. Every key is checked: an unknown or repeated key is an error, never ignored, and
so is a wrong type, a non-integer pose, a footprint outside the grid, on a wall or over another
object (within the initial or within the target layout). Errors are one line,
``file: instance k: object "name": what is wrong``.

Writing (:func:`write_scenario`) produces this layout: a shape that is a full rectangle from
``(0, 0)`` is written as ``rect`` (so the order of its cells is not kept; footprints depend only
on the set), any other as ``cells``; walls as a list of cells in their order; names always
double-quoted.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import yaml

from .instance_errors import (
    PRIMITIVE_NAMES,
    InstanceFileError,
    as_problem_list,
    problem_with_labels,
    read_bytes,
    write_new_file,
)
from npmo.schema import StrictLoader

from .problem import DEFAULT_CELL_SIZE_M, DEFAULT_GRID_SIZE, Problem

__all__ = ["read_scenario", "write_scenario", "InstanceFileError"]

_BaseDumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)

SCENARIO_KEYS = ("grid_size", "cell_size", "walls", "objects", "expert_actions")
OBJECT_KEYS = ("name", "rect", "cells", "initial", "target", "slot")
WALL_RECT_KEYS = ("from", "to")
_LINE_WIDTH = 100


# -- reading -------------------------------------------------------------------------------------


def _type_name(value) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, bool):
        return f"the boolean {value!r}"
    if isinstance(value, str):
        return f"the string {value!r}"
    return f"{type(value).__name__} {value!r}"


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _label(name) -> str:
    return f"object {json.dumps(name, ensure_ascii=False)}"


class _Reader:
    def __init__(self, path) -> None:
        self.path = path

    def error(self, message: str, instance: int | None = None, obj: str | None = None) -> InstanceFileError:
        return InstanceFileError(self.path, message, instance=instance, obj=obj)

    def check_keys(self, mapping: dict, allowed, k, obj, what: str) -> None:
        for key in mapping:
            if key not in allowed:
                raise self.error(f"unknown key {key!r} in {what} (allowed: {', '.join(allowed)})", k, obj)

    def int_pair(self, value, what: str, k, obj) -> tuple[int, int]:
        if not (isinstance(value, list) and len(value) == 2 and all(_is_int(v) for v in value)):
            raise self.error(f"{what}: expected a pair of integers [a, b], got {_type_name(value)}", k, obj)
        return (value[0], value[1])

    def document(self, doc) -> list[Problem]:
        if doc is None:
            raise self.error("empty file (no scenario)")
        if not isinstance(doc, dict):
            raise self.error(f"expected a mapping (one scenario, or 'scenarios: [...]'), got {_type_name(doc)}")
        if "scenarios" in doc:
            for key in doc:
                if key != "scenarios":
                    raise self.error(f"unknown key {key!r} beside 'scenarios' (a file with 'scenarios' holds only that key)")
            scenarios = doc["scenarios"]
            if not isinstance(scenarios, list):
                raise self.error(f"'scenarios': expected a list of scenarios, got {_type_name(scenarios)}")
            if not scenarios:
                raise self.error("'scenarios' is empty (no scenario)")
            return [self.scenario(s, k) for k, s in enumerate(scenarios)]
        return [self.scenario(doc, 0)]

    def scenario(self, sc, k: int) -> Problem:
        if not isinstance(sc, dict):
            raise self.error(f"expected a scenario mapping, got {_type_name(sc)}", k)
        self.check_keys(sc, SCENARIO_KEYS, k, None, "a scenario")
        if "objects" not in sc:
            raise self.error("missing key 'objects'", k)
        grid_size = sc.get("grid_size", DEFAULT_GRID_SIZE)
        if not _is_int(grid_size):
            raise self.error(f"'grid_size': expected an integer number of cells, got {_type_name(grid_size)}", k)
        if grid_size < 2:
            raise self.error(f"'grid_size': {grid_size} is too small (at least 2)", k)
        cell_size = self.cell_size(sc.get("cell_size", DEFAULT_CELL_SIZE_M), k)
        walls = self.walls(sc.get("walls", []), grid_size, k)
        objects = sc["objects"]
        if not isinstance(objects, list):
            raise self.error(f"'objects': expected a list of objects, got {_type_name(objects)}", k)
        if not objects:
            raise self.error("'objects' is empty (a scenario has at least one object)", k)
        names, labels, shapes, initial, target, slots = [], [], [], [], [], []
        for j, ob in enumerate(objects):
            name, shape, ini, tgt, slot = self.obj(ob, j, grid_size, k)
            label = _label(name)
            if name in names:
                raise self.error(f"name used by an earlier object too (objects[{j}])", k, label)
            names.append(name)
            labels.append(label)
            shapes.append(shape)
            initial.append(ini)
            target.append(tgt)
            slots.append(slot)
        given = [s is not None for s in slots]
        if any(given) and not all(given):
            j = given.index(False)
            raise self.error("has no 'slot', but other objects do (give every object a slot or none)", k, labels[j])
        if all(given):
            for j, s in enumerate(slots):
                if slots.index(s) != j:
                    raise self.error(f"slot {s} is taken by {labels[slots.index(s)]} already", k, labels[j])
        actions = self.actions(sc.get("expert_actions", []), names, k)
        return problem_with_labels(
            self.path,
            k,
            tuple(labels),
            shapes=tuple(shapes),
            initial=tuple(initial),
            target=tuple(target),
            walls=tuple(walls),
            grid_size=grid_size,
            cell_size=cell_size,
            names=tuple(names),
            slots=tuple(slots) if all(given) else (),
            expert_actions=tuple(actions),
        )

    def cell_size(self, value, k: int) -> float:
        number = value  # the loader reads 1e-3 (no dot) as a number
        if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number) or number <= 0:
            raise self.error(f"'cell_size': expected a positive number of metres, got {_type_name(value)}", k)
        return number

    def walls(self, value, m: int, k: int) -> list[tuple[int, int]]:
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error(f"'walls': expected a list of cells [x, y] and rectangles {{from: [x0, y0], to: [x1, y1]}}, got {_type_name(value)}", k)
        cells: list[tuple[int, int]] = []
        for j, item in enumerate(value):
            where = f"walls[{j}]"
            if isinstance(item, dict):
                self.check_keys(item, WALL_RECT_KEYS, k, where, "a wall rectangle")
                for key in WALL_RECT_KEYS:
                    if key not in item:
                        raise self.error(f"missing key {key!r} in a wall rectangle", k, where)
                (x0, y0) = self.int_pair(item["from"], "'from'", k, where)
                (x1, y1) = self.int_pair(item["to"], "'to'", k, where)
                for corner in ((x0, y0), (x1, y1)):
                    if not (0 <= corner[0] < m and 0 <= corner[1] < m):
                        raise self.error(f"wall rectangle corner {list(corner)} outside the {m} x {m} grid", k, where)
                cells.extend(
                    (x, y) for x in range(min(x0, x1), max(x0, x1) + 1) for y in range(min(y0, y1), max(y0, y1) + 1)
                )
            else:
                x, y = self.int_pair(item, "wall cell", k, where)
                if not (0 <= x < m and 0 <= y < m):
                    raise self.error(f"wall cell ({x}, {y}) outside the {m} x {m} grid", k, where)
                cells.append((x, y))
        return cells

    def obj(self, ob, j: int, m: int, k: int):
        where = f"objects[{j}]"
        if not isinstance(ob, dict):
            raise self.error(f"expected an object mapping (name, rect or cells, initial, target), got {_type_name(ob)}", k, where)
        if "name" in ob:
            name = ob["name"]
            if _is_int(name):
                name = str(name)
            if not isinstance(name, str) or not name:
                raise self.error(f"'name': expected a non-empty string, got {_type_name(ob['name'])}", k, where)
            where = _label(name)
        self.check_keys(ob, OBJECT_KEYS, k, where, "an object")
        for key in ("name", "initial", "target"):
            if key not in ob:
                raise self.error(f"missing key {key!r}", k, where)
        if ("rect" in ob) == ("cells" in ob):
            raise self.error("give exactly one shape: 'rect: [W, H]' or 'cells: [[a, b], ...]'", k, where)
        if "rect" in ob:
            rect = ob["rect"]
            if not (isinstance(rect, list) and len(rect) == 2 and all(_is_int(v) for v in rect)):
                raise self.error(f"'rect': expected [W, H], two integers, got {_type_name(rect)}", k, where)
            w, h = rect
            if not (1 <= w <= 2 * m and 1 <= h <= 2 * m):
                raise self.error(f"'rect': {w} x {h} cannot fit the {m} x {m} grid (sides 1..{2 * m})", k, where)
            shape = tuple((a, b) for a in range(w) for b in range(h))
        else:
            cells = ob["cells"]
            if not isinstance(cells, list) or not cells:
                raise self.error(f"'cells': expected a non-empty list of local cells [a, b], got {_type_name(cells)}", k, where)
            shape = tuple(self.int_pair(c, f"'cells' entry {i}", k, where) for i, c in enumerate(cells))
        poses = []
        for key in ("initial", "target"):
            pose = ob[key]
            if not (isinstance(pose, list) and len(pose) == 3):
                raise self.error(f"{key!r}: expected a pose [x, y, r], got {_type_name(pose)}", k, where)
            for v in pose:
                if not _is_int(v):
                    raise self.error(f"{key!r}: expected integers [x, y, r], got {_type_name(v)} in {pose!r}", k, where)
            poses.append(tuple(pose))
        slot = ob.get("slot")
        if "slot" in ob and not (_is_int(slot) and slot >= 0):
            raise self.error(f"'slot': expected a non-negative integer, got {_type_name(slot)}", k, where)
        return name, shape, poses[0], poses[1], slot

    def actions(self, value, names: list[str], k: int) -> list[tuple[int, int]]:
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error(f"'expert_actions': expected a list of [object name, primitive], got {_type_name(value)}", k)
        index = {n: i for i, n in enumerate(names)}
        out = []
        for j, item in enumerate(value):
            where = f"expert_actions[{j}]"
            if not (isinstance(item, list) and len(item) == 2):
                raise self.error(f"expected [object name, primitive], got {_type_name(item)}", k, where)
            name, prim = item
            if _is_int(name):
                name = str(name)
            if not isinstance(name, str) or name not in index:
                raise self.error(f"names no object: {name!r}", k, where)
            if isinstance(prim, str) and prim in PRIMITIVE_NAMES:
                code = PRIMITIVE_NAMES.index(prim)
            elif _is_int(prim) and 0 <= prim < len(PRIMITIVE_NAMES):
                code = prim
            else:
                raise self.error(
                    f"unknown primitive {prim!r} (one of {', '.join(PRIMITIVE_NAMES)} or 0..4)", k, _label(name)
                )
            out.append((index[name], code))
        return out


def _parse(path, data: bytes):
    if not data.strip():
        raise InstanceFileError(path, "empty file (no scenario)")
    try:
        return yaml.load(data, Loader=StrictLoader)  # noqa: S506 - a safe loader
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        what = exc.problem or exc.context or "malformed"
        raise InstanceFileError(path, f"not valid YAML: {what}{where}") from None
    except yaml.YAMLError as exc:
        raise InstanceFileError(path, f"not valid YAML: {exc}") from None
    except RecursionError:
        raise InstanceFileError(path, "not valid YAML: nested too deeply") from None


def read_scenario(path: str | Path) -> list[Problem]:
    """The scenarios of a YAML file, as :class:`Problem` values (see the module doc)."""
    doc = _parse(path, read_bytes(path))
    return _Reader(path).document(doc)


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
    if p.expert_actions:
        lines.append("expert_actions:")
        for o, prim in p.expert_actions:
            lines.append(f"  - [{_scalar(str(p.names[o]), quoted=True)}, {PRIMITIVE_NAMES[prim]}]")
    return "\n".join(lines).split("\n")


def dumps_scenarios(problems) -> str:
    """The YAML text :func:`write_scenario` writes for ``problems`` (a list of Problem, or one)."""
    items = as_problem_list("<text>", problems)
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
    write_new_file(path, dumps_scenarios(items).encode("utf-8"), overwrite=overwrite)
