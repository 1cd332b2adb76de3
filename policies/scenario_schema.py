"""The YAML scenario file's structure, declared on the config schema (npmo.schema), and its errors.

The models say what each key takes (types, ranges, required and known keys); reading a file
validates it against them in one go, so every structural mistake of a file is reported at once.
What needs the grid (a footprint off the grid or over a wall, overlaps, a rectangle too large, a
duplicated name or slot, an action naming no object) is the second pass in ``scenario_yaml``.

Errors keep the scenario reader's own form, one line each,
``file: instance k: object "name": 'target': expected a pose [x, y, r] of integers, got ...``
(the object part is ``walls[j]`` or ``expert_actions[j]`` for those lists' items), rather than the
config files' dotted keys: the object's name is what an operator looks for. Each field's
``description`` is the "expected" phrase of its message and its description in the JSON schema
(``npmo.schema.file_schema(Scenario)``).
"""

from __future__ import annotations

import json
import typing
from typing import Annotated, Any, ClassVar, Union

from pydantic import AfterValidator, BeforeValidator, Discriminator, Field, Tag, ValidationError, model_validator
from pydantic.fields import FieldInfo

from npmo.schema import OWN_MESSAGE, Schema, problem, shown

from .colors import parse_color
from .instance_errors import InstanceFileError
from .problem import DEFAULT_CELL_SIZE_M, DEFAULT_GRID_SIZE, MAX_GRID_SIZE

CELL = "a pair of integers [x, y]"
LOCAL_CELL = "a pair of integers [a, b]"
ACTION = "[object name, primitive]"
RECT = "[W, H], two integers"
COLOR = "a palette name, '#rrggbb' or [r, g, b] of integers 0..255"
_UNKNOWN_KEY = ("extra_forbidden", "invalid_key")  # a key not declared; one not a string


NAME_LONGEST = 64  # characters of an object's name: the label status lines and messages print


def _name_from_int(value: Any) -> Any:
    """A name YAML reads as an integer (``name: 7``) is the string ``"7"``."""
    return str(value) if isinstance(value, int) and not isinstance(value, bool) else value


def name_problem(name: str) -> str | None:
    """What is wrong with an object's name as a label (too long, a control character), or None."""
    if len(name) > NAME_LONGEST:
        return f"longer than {NAME_LONGEST} characters ({len(name)})"
    if not name.isprintable():
        return f"{shown(name)} is not one line of printable text (a control character: newline, tab, escape code)"
    return None


def _checked_name(name: str) -> str:
    reason = name_problem(name)
    if reason:
        raise problem(f"'name': {reason}")
    return name


Name = Annotated[str, BeforeValidator(_name_from_int), Field(min_length=1), AfterValidator(_checked_name)]
Pose = Annotated[list[int], Field(min_length=3, max_length=3)]
Cell = Annotated[list[int], Field(min_length=2, max_length=2, description=CELL)]
LocalCell = Annotated[list[int], Field(min_length=2, max_length=2, description=LOCAL_CELL)]
Rect = Annotated[list[int], Field(min_length=2, max_length=2, description=RECT)]
Action = Annotated[list[Union[str, int]], Field(min_length=2, max_length=2, description=ACTION)]


def _checked_color(value: Any) -> Any:
    """A colour as the file gives it, kept as given, once ``parse_color`` reads it (its message
    otherwise, under the key)."""
    try:
        parse_color(value)
    except ValueError as exc:
        raise problem(f"'color': {exc}") from None
    return value


Color = Annotated[Union[str, list[int]], BeforeValidator(_checked_color)]


class WallRect(Schema):
    """A rectangle of wall cells, both corners inclusive."""

    WHAT: ClassVar[str] = "a wall rectangle"
    MISSING_IN: ClassVar[str] = " in a wall rectangle"  # its label (walls[j]) does not say it is one
    from_: Cell = Field(alias="from", description=CELL)
    to: Cell = Field(description=CELL)


def _wall_kind(value: Any) -> str:
    return "rect" if isinstance(value, dict) else "cell"


Wall = Annotated[Union[Annotated[Cell, Tag("cell")], Annotated[WallRect, Tag("rect")]], Discriminator(_wall_kind)]


class ObjectEntry(Schema):
    """One object: its name, its shape (``rect`` or ``cells``), its poses, optionally its slot and
    its colour (``npmo.policies.colors``; none: the default palette's for its place in the list)."""

    WHAT: ClassVar[str] = "an object"
    AS_MAPPING: ClassVar[str] = "an object mapping (name, rect or cells, initial, target)"
    name: Name = Field(description="a non-empty string")
    rect: Rect | None = Field(None, description=RECT)
    cells: list[LocalCell] | None = Field(None, min_length=1, description="a non-empty list of local cells [a, b]")
    initial: Pose = Field(description="a pose [x, y, r] of integers")
    target: Pose = Field(description="a pose [x, y, r] of integers")
    slot: int | None = Field(None, ge=0, description="a non-negative integer")
    color: Color | None = Field(None, description=COLOR)

    @model_validator(mode="after")
    def _one_shape(self) -> "ObjectEntry":
        given = self.model_fields_set
        for key in ("rect", "cells", "slot", "color"):
            if key in given and getattr(self, key) is None:
                hint = " (YAML reads an unquoted #rrggbb as a comment: quote it)" if key == "color" else ""
                raise problem(f"{key!r}: expected {type(self).model_fields[key].description}, got nothing (null){hint}")
        if ("rect" in given) == ("cells" in given):
            raise problem("give exactly one shape: 'rect: [W, H]' or 'cells: [[a, b], ...]'")
        return self


class Scenario(Schema):
    """One scenario: the grid, its walls, the objects, optionally an expert's moves."""

    WHAT: ClassVar[str] = "a scenario"
    AS_MAPPING: ClassVar[str] = "a scenario mapping"
    grid_size: int = Field(DEFAULT_GRID_SIZE, ge=2, le=MAX_GRID_SIZE,
                           description=f"an integer number of cells per side, 2..{MAX_GRID_SIZE}")
    cell_size: int | float = Field(DEFAULT_CELL_SIZE_M, gt=0, description="a positive number of metres")
    walls: list[Wall] | None = Field(
        None, description="a list of cells [x, y] and rectangles {from: [x0, y0], to: [x1, y1]}")
    objects: list[ObjectEntry] = Field(min_length=1, description="a list of objects, at least one")
    expert_actions: list[Action] | None = Field(None, description=f"a list of {ACTION}")


class ScenarioList(Schema):
    """A file of several scenarios: ``scenarios: [...]`` and nothing beside it."""

    scenarios: list[Scenario] = Field(min_length=1, description="a list of scenarios, at least one")


# -- errors --------------------------------------------------------------------------------------


def structure_errors(path: Any, exc: ValidationError, doc: dict[str, Any], listed: bool) -> list[InstanceFileError]:
    """One error per problem pydantic found in ``doc`` (once each, in the file's order)."""
    out: list[InstanceFileError] = []
    for error in exc.errors(include_url=False):
        found = _located(path, error, doc, listed)
        if str(found) not in (str(e) for e in out):
            out.append(found)
    return out


def _located(path: Any, error: Any, doc: dict[str, Any], listed: bool) -> InstanceFileError:
    loc = list(error["loc"])
    if not listed:
        obj, message = _in_scenario(error, loc, doc)
        return InstanceFileError(path, message, instance=0, obj=obj)
    if len(loc) >= 2 and loc[0] == "scenarios" and isinstance(loc[1], int):
        obj, message = _in_scenario(error, loc[2:], doc["scenarios"][loc[1]])
        return InstanceFileError(path, message, instance=loc[1], obj=obj)
    if error["type"] in _UNKNOWN_KEY:
        return InstanceFileError(path, f"unknown key {shown(loc[0])} beside 'scenarios' (a file with 'scenarios' holds "
                                       "only that key)")
    return InstanceFileError(path, _in_model(ScenarioList, error, loc, doc))


def _in_scenario(error: Any, loc: list[Any], data: Any) -> tuple[str | None, str]:
    """(the object part, the message) of an error at ``loc`` within one scenario ``data``."""
    if len(loc) < 2 or loc[0] not in ("walls", "objects", "expert_actions") or not isinstance(loc[1], int):
        return None, _in_model(Scenario, error, loc, data)
    key, j, inner = loc[0], loc[1], loc[2:]
    item = data[key][j]
    if key == "objects":
        return object_label(item, j), _in_model(ObjectEntry, error, inner, item)
    if key == "walls" and inner[:1] == ["rect"]:
        return f"walls[{j}]", _in_model(WallRect, error, inner[1:], item)
    if key == "walls":
        return f"walls[{j}]", f"wall cell: expected {CELL}, got {type_name(item)}"
    return f"expert_actions[{j}]", f"expected {ACTION}, got {type_name(item)}"


def _in_model(model: type[Schema], error: Any, loc: list[Any], data: Any) -> str:
    """The message of an error at ``loc`` within ``data``, a mapping ``model`` reads."""
    if error["type"] == OWN_MESSAGE:
        return str(error["ctx"]["message"])
    if not loc:
        return f"expected {getattr(model, 'AS_MAPPING', 'a mapping')}, got {type_name(data)}"
    key, inside = loc[0], [p for p in loc[1:] if isinstance(p, int)]  # str parts: a union's tags
    fields = _by_key(model)
    what = getattr(model, "WHAT", "the file")
    if error["type"] in _UNKNOWN_KEY or key not in fields:
        return f"unknown key {shown(key)} in {what} (allowed: {', '.join(fields)})"
    if error["type"] == "missing":
        return f"missing key {key!r}{getattr(model, 'MISSING_IN', '')}"
    field, value = fields[key], data[key]
    if inside and _entry(field):
        return f"{key!r} entry {inside[0]}: expected {_entry(field)}, got {type_name(value[inside[0]])}"
    if inside:
        return f"{key!r}: expected {field.description}, got {type_name(_item(value, inside))} in {shown(value)}"
    if error["type"] == "too_short" and value == []:
        return f"{key!r} is empty (expected {field.description})"
    return f"{key!r}: expected {field.description}, got {type_name(value)}"


def _by_key(model: type[Schema]) -> dict[str, FieldInfo]:
    return {field.alias or name: field for name, field in model.model_fields.items()}


def _entry(field: FieldInfo) -> str | None:
    """What each entry of a list-of-lists field takes (``'cells' entry 1: expected ...``), else None."""
    annotation = field.annotation
    for arg in typing.get_args(annotation) or (annotation,):
        if typing.get_origin(arg) is list:
            (item,) = typing.get_args(arg)
            described = [m.description for m in getattr(item, "__metadata__", ()) if isinstance(m, FieldInfo)]
            return described[0] if described else None
    return None


def _item(value: Any, inside: list[int]) -> Any:
    for index in inside:
        if not isinstance(value, list) or index >= len(value):
            break
        value = value[index]
    return value


def object_label(item: Any, j: int) -> str:
    """``object "box1"`` for an object whose name can be read (and is a valid name), else ``objects[j]``."""
    name = _name_from_int(item.get("name")) if isinstance(item, dict) else None
    return label(name) if isinstance(name, str) and name and name_problem(name) is None else f"objects[{j}]"


def label(name: str) -> str:
    return f"object {json.dumps(name, ensure_ascii=False)}"


def type_name(value: Any) -> str:
    """``the string 'x'``, ``float 3.5``, ``a list [1, 2]``: what a message says it got."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list {shown(value)}"
    if isinstance(value, bool):
        return f"the boolean {value!r}"
    if isinstance(value, str):
        return f"the string {shown(value)}"
    return f"{type(value).__name__} {shown(value)}"

