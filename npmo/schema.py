"""One way to read a YAML file into typed settings: the loader, the strict model base, the errors.

Every file kind npmo reads (the runtime config, the hand-eye config, the calibration file, the
scenarios) declares its schema as pydantic models on :class:`Schema` beside its owner, with ranges
and units on the fields, and reads its file through :func:`read_yaml` and :func:`validate`.

- :class:`StrictLoader` is PyYAML's safe loader (the C one where PyYAML has it: scenario files
  are large) that refuses a key given twice in one mapping, naming the key and the line, and reads
  ``5e-5`` and ``1e3`` as numbers (YAML 1.2; PyYAML's YAML 1.1 rules read them as strings).
- :class:`Schema` models are strict (no ``"3"`` for 3, no ``1`` for ``true``), frozen and refuse
  unknown keys. Two conveniences the YAML needs: a list is accepted for a tuple, and an integral
  float (``3.0``) for an integer.
- Bounds, each a one-line error: :func:`read_capped` (under :func:`read_yaml`, and the scenario
  reader's) refuses what is not a regular file (a FIFO, ``/dev/zero``) and a file over 8 MB
  before reading it; :func:`load_bounded` (under :func:`parse_yaml`, and the scenario reader's)
  a document of more values than 100000 (or than its text has characters) once its aliases and
  merge keys are expanded, or nested deeper than 64 levels: no reader, nor pydantic, nor a
  message quoting a value walks a "billion laughs" document.
- :func:`validate` reports every error of a file at once, one line each,
  ``FILE: dotted.key: expected a number > 0, got 'fast'``: the message says what the field takes
  (type, range, choices), read from the field itself, and the value given. A validator with its
  own message raises :func:`problem`. A value is quoted by :func:`shown` (``npmo.quoting``:
  bounded, at most 80 characters, control characters escaped), a key by :func:`safe_name`.

This module imports no npmo folder: every folder may import it.
"""

from __future__ import annotations

import collections.abc
import errno
import itertools
import math
import os
import re
import stat
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import annotated_types
import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, GetCoreSchemaHandler, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError, core_schema

from .quoting import cut
from .quoting import safe_name as safe_name, shown as shown  # re-exported: the one way to quote a value

# The error type of a validator's own message (see problem()).
OWN_MESSAGE = "npmo"


class SchemaError(ValueError):
    """A bad file: one line per problem, each ``{file}: {dotted.key}: {what is wrong}``."""

    def __init__(self, lines: str | list[str]) -> None:
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


def problem(message: str, key: str | None = None) -> PydanticCustomError:
    """An error whose message is ``message`` as it stands (raise it from a validator); a model's
    validator names the field it is about with ``key``."""
    return PydanticCustomError(OWN_MESSAGE, "{message}", {"message": message, "key": key})


# -- the loader ---------------------------------------------------------------------------------

MAX_YAML_BYTES = 8_000_000  # a settings file's text; a scenario file of many instances may be larger
MAX_YAML_VALUES = 100_000  # values once aliases and merges are expanded, or the text's length if more
MAX_YAML_DEPTH = 64  # mappings and lists nested in one another

_YAML_12_EXPONENT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class StrictLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """The safe loader refusing a key given twice in one mapping and reading ``5e-5`` as a float."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                if not isinstance(key, collections.abc.Hashable):
                    continue  # the base class refuses it ("found unhashable key")
                if key in seen:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {shown(key)}", key_node.start_mark)
                seen.add(key)
        mapping: dict[Any, Any] = super().construct_mapping(node, deep)
        return mapping

    merge_budget = MAX_YAML_VALUES  # key-value pairs merge keys may copy in one document (load_bounded sets it)
    _merged = 0

    def flatten_mapping(self, node: yaml.MappingNode) -> None:
        """PyYAML's merge keys (``<<: *base``, ``<<: [*a, *b]``), counting the pairs they copy
        against ``merge_budget`` before copying: merging a large mapping many times over, or
        merges of merges, would otherwise take a time that grows with their product."""
        for key_node, value_node in list(node.value):
            if key_node.tag != "tag:yaml.org,2002:merge":
                continue
            sources = value_node.value if isinstance(value_node, yaml.SequenceNode) else [value_node]
            for source in sources:
                if isinstance(source, yaml.MappingNode):  # others: the base class names the error
                    self._count_merged(len(source.value))
                    self.flatten_mapping(source)
                    self._count_merged(len(source.value))
        super().flatten_mapping(node)

    def _count_merged(self, pairs: int) -> None:
        self._merged += pairs
        if self._merged > self.merge_budget:
            raise _too_many(self.merge_budget)


StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML_12_EXPONENT, list("-+0123456789"))


def yaml_problem(exc: yaml.YAMLError) -> str:
    """``line 3: not valid YAML (expected ',' or ']')``; a duplicate key reads ``line 3: duplicate key 'x'``."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f"line {mark.line + 1}: " if mark is not None else ""
    what = getattr(exc, "problem", None) or getattr(exc, "context", None) or ""
    if not what and not isinstance(exc, yaml.MarkedYAMLError):
        what = str(exc)  # load_bounded's own: a scalar Python cannot hold
    if what.startswith("duplicate key"):
        return where + what
    return f"{where}not valid YAML" + (f" ({what})" if what else "")


# -- bounds on what a file may ask of the reader -----------------------------------------------

class InputRefused(ValueError):
    """An input refused as a whole, the message saying why without naming it (``not a regular
    file``, ``larger than 8 MB``): the reader prefixes its file."""


def read_capped(path: str | os.PathLike[str], max_bytes: int | None = MAX_YAML_BYTES) -> bytes:
    """The bytes of the regular file ``path``; :class:`InputRefused` for a FIFO or a device (opening
    it does not wait for a FIFO's writer) and for a file over ``max_bytes`` (None: any size),
    checked before reading; OSError for what cannot be opened (IsADirectoryError: a directory)."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    with open(fd, "rb", closefd=True) as fh:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        if not stat.S_ISREG(info.st_mode):
            raise InputRefused("not a regular file")
        if max_bytes is None:
            return fh.read()
        if info.st_size > max_bytes:
            raise InputRefused(_larger_than(max_bytes))
        data = fh.read(max_bytes + 1)  # a file growing while it is read
    if len(data) > max_bytes:
        raise InputRefused(_larger_than(max_bytes))
    return data


def _larger_than(max_bytes: int) -> str:
    return f"larger than {max_bytes / 1e6:g} MB"


def load_bounded(text: str | bytes, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The YAML document in ``text`` read by :class:`StrictLoader`, within bounds: a text over
    ``max_bytes``, a document of more values than :data:`MAX_YAML_VALUES` (or than its text has
    characters, if more) once its aliases and merge keys are expanded, or one nested deeper than
    :data:`MAX_YAML_DEPTH` is :class:`InputRefused`, so that no reader (nor pydantic, nor a
    message's quote) walks a "billion laughs" document. PyYAML's own errors pass through; a
    scalar Python cannot hold (a 5000-digit integer, the 13th month) is a ``yaml.YAMLError``."""
    if len(text) > max_bytes:
        raise InputRefused(_larger_than(max_bytes))
    budget = max(MAX_YAML_VALUES, len(text))
    loader = StrictLoader(text)
    loader.merge_budget = budget
    try:
        document = loader.get_single_data()
    except ValueError as exc:  # a scalar's constructor: int("1" * 5000), date(2020, 13, 1)
        if isinstance(exc, InputRefused):
            raise
        raise yaml.YAMLError(f"a value it cannot read: {cut(str(exc))}") from None
    finally:
        loader.dispose()
    _check_expanded(document, budget)
    return document


def _too_many(budget: int) -> InputRefused:
    return InputRefused(f"too large once its aliases are expanded (over {budget} values)")


def _check_expanded(document: Any, budget: int) -> None:
    """:class:`InputRefused` where ``document`` has more than ``budget`` values counted as if its
    aliases were copies, or nests deeper than :data:`MAX_YAML_DEPTH`. Iterative, and it stops at
    the first value past either bound: it never visits more than ``budget`` values."""
    count = 1
    stack: list[typing.Iterator[Any]] = []
    if _is_container(document):
        stack.append(_children(document))
    while stack:
        value = next(stack[-1], _END)
        if value is _END:
            stack.pop()
            continue
        count += 1
        if count > budget:
            raise _too_many(budget)
        if _is_container(value):
            if len(stack) >= MAX_YAML_DEPTH:
                raise InputRefused(f"nested deeper than {MAX_YAML_DEPTH} levels")
            stack.append(_children(value))


_END = object()


def _is_container(value: Any) -> bool:
    return isinstance(value, (dict, list, tuple, set, frozenset))


def _children(value: Any) -> typing.Iterator[Any]:
    return itertools.chain.from_iterable(value.items()) if isinstance(value, dict) else iter(value)


def parse_yaml(text: str | bytes, source: str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The YAML document in ``text`` (None for an empty one); :class:`SchemaError` for bad YAML
    and for a document beyond :func:`load_bounded`'s bounds, one line naming ``source``."""
    try:
        return load_bounded(text, max_bytes)
    except InputRefused as exc:
        raise SchemaError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        raise SchemaError(f"{source}: {yaml_problem(exc)}") from None
    except RecursionError:
        raise SchemaError(f"{source}: not valid YAML (nested too deeply)") from None


def read_yaml(path: str | os.PathLike[str], source: str | None = None, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The YAML document in the file ``path``; :class:`SchemaError` naming it for what cannot be
    read: no such file, not a regular file (a FIFO, ``/dev/zero``), over ``max_bytes``, not UTF-8."""
    source = str(path) if source is None else source
    try:
        text = read_capped(path, max_bytes).decode("utf-8")
    except InputRefused as exc:
        raise SchemaError(f"{source}: {exc}") from None
    except FileNotFoundError:
        raise SchemaError(f"{source}: no such file") from None
    except UnicodeDecodeError:
        raise SchemaError(f"{source}: not UTF-8 text") from None
    except OSError as exc:
        raise SchemaError(f"{source}: cannot read: {exc.strerror or exc}") from None
    return parse_yaml(text, source, max_bytes)


S = typing.TypeVar("S", bound="Schema")

# -- the model base and its field types ---------------------------------------------------------


class Schema(BaseModel):
    """A strict, frozen settings model refusing unknown keys."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)

    def to_dict(self) -> dict[str, Any]:
        """Every setting as plain YAML-able values (lists for tuples)."""
        return {name: plain(getattr(self, name)) for name in type(self).model_fields}

    def replace(self, **changes: Any) -> typing.Self:
        """A copy with ``changes`` (values or section objects), validated like a file's."""
        return type(self).model_validate({**dict(self), **changes})


def plain(value: Any) -> Any:
    """Models, dataclasses and tuples as dicts and lists, for YAML and JSON."""
    import dataclasses

    if isinstance(value, Schema):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    return value


def _list_as_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _integral_as_int(value: Any) -> Any:
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def _not_blank(value: Any) -> Any:
    if isinstance(value, str) and not value.strip():
        raise ValueError("blank")
    if isinstance(value, str) and not value.isprintable():
        raise problem(f"expected one line of printable text (no control characters), got {shown(value)}")
    return value


Int = Annotated[int, BeforeValidator(_integral_as_int)]
"""An integer; ``3.0`` is 3 (YAML writes what a person typed)."""
Text = Annotated[str, BeforeValidator(_not_blank)]
"""A non-empty string, not only spaces, of printable characters (no newline, tab or escape code)."""
Vec3 = Annotated[tuple[float, float, float], BeforeValidator(_list_as_tuple)]
"""Three numbers (a YAML list), e.g. a position."""


@dataclass(frozen=True)
class Via:
    """``Annotated[T, Via(Model, build)]``: a field of a plain type ``T`` (a value class another
    folder owns), read as ``Model`` (its schema: ranges, units) and built with ``build``; an instance
    of ``T`` is accepted as it stands. ``build``'s ValueError is the field's error."""

    model: type[Schema]
    build: Callable[[Any], Any]

    def __get_pydantic_core_schema__(self, source: type, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        def as_model_input(value: Any) -> Any:
            return self.model.model_validate(plain(value)) if isinstance(value, source) else value

        def build(model: Any) -> Any:
            try:
                return self.build(model)
            except ValueError as exc:
                raise problem(str(exc)) from None

        return core_schema.chain_schema([
            core_schema.no_info_before_validator_function(as_model_input, handler.generate_schema(self.model)),
            core_schema.no_info_plain_validator_function(build)])


def vector(n: int, item: type = float, **bounds: Any) -> Any:
    """A tuple of ``n`` numbers (a YAML list), each within ``bounds`` (``ge``, ``le``, ``gt``, ``lt``)."""
    from pydantic import Field

    element = Annotated[item, Field(**bounds)] if bounds else item
    if item is int:
        element = Annotated[element, BeforeValidator(_integral_as_int)]
    return Annotated[tuple[(element,) * n], BeforeValidator(_list_as_tuple)]  # type: ignore[misc]


# -- errors -------------------------------------------------------------------------------------


def validate(model: type[S], data: Any, source: str, top: str = "sections") -> S:
    """``data`` (parsed YAML) as ``model``; :class:`SchemaError` with every problem, one line each."""
    if not isinstance(data, dict):
        raise SchemaError(f"{source}: top level: expected a mapping of {top}, got {kind(data)}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise SchemaError(error_lines(exc, model, data, source)) from None


def error_lines(exc: ValidationError, model: type[BaseModel], data: Any, source: str) -> list[str]:
    """One line per error of ``exc``, once per key, in the file's order."""
    lines: list[str] = []
    for error in exc.errors(include_url=False):
        line = f"{source}: {_message(error, model, data)}"
        if line not in lines:
            lines.append(line)
    return lines


def _message(error: Any, model: type[BaseModel], data: Any) -> str:
    """``dotted.key: what is wrong`` for one pydantic error."""
    loc = [part for part in error["loc"] if not (isinstance(part, str) and "[" in part)]  # union/function tags
    owner, field, depth = _field_at(model, loc)
    named = field is not None or error["type"] == "extra_forbidden"  # loc[depth] is the key meant
    key = _dotted(loc[: depth + 1 if named else depth]) or "top level"
    value = _value_at(data, loc[: depth + 1 if named else depth])
    if error["type"] == OWN_MESSAGE:
        inner = error["ctx"].get("key")
        if inner:
            key = inner if key == "top level" else f"{key}.{inner}"
        return f"{key}: {error['ctx']['message']}"
    if error["type"] == "extra_forbidden":
        return f"{key}: unknown key (known: {', '.join(sorted(owner.model_fields))})"
    inside = len(loc) > depth + 1  # an item of the field's value: the message is about the whole value
    if error["type"] == "missing" and not inside:
        return f"{key}: missing" + (f" ({field.description})" if field is not None and field.description else "")
    if field is None or _section_type(field) is not None:
        return f"{key}: expected a mapping of keys, got {kind(value)}"
    return f"{key}: expected {expected(field, value)}, got {shown(value)}"


def _field_at(model: type[BaseModel], loc: list[Any]) -> tuple[type[BaseModel], FieldInfo | None, int]:
    """The deepest model along ``loc``, the field of it ``loc`` names (None: the model itself) and
    how many parts of ``loc`` lead to that model."""
    owner, depth = model, 0
    while depth < len(loc):
        field = owner.model_fields.get(loc[depth]) if isinstance(loc[depth], str) else None
        if field is None:
            return owner, None, depth
        inner = _section_type(field)
        step = 1
        if inner is None and _item_model(field) is not None and depth + 2 < len(loc) and isinstance(loc[depth + 1], int):
            inner, step = _item_model(field), 2  # an item of a list of mappings: key[k].field
        if inner is None or depth + 1 == len(loc):
            return owner, field, depth
        owner, depth = inner, depth + step
    return owner, None, depth


def _section_type(field: FieldInfo) -> type[BaseModel] | None:
    """The model a field holds (a section), or None."""
    inner, metadata, _ = _strip(field.annotation)
    metadata = [*metadata, *field.metadata]
    via = [m.model for m in metadata if isinstance(m, Via)]
    if via:
        return via[0]
    return inner if isinstance(inner, type) and issubclass(inner, BaseModel) else None


def _item_model(field: FieldInfo) -> type[BaseModel] | None:
    annotation = _strip(field.annotation)[0]
    if typing.get_origin(annotation) is list:
        item = _strip(typing.get_args(annotation)[0])[0]
        if isinstance(item, type) and issubclass(item, BaseModel):
            return item
    return None


def _dotted(parts: list[Any]) -> str:
    """``residuals.per_view[2].rms_px``"""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{safe_name(p)}" for p in parts).lstrip(".")


def _value_at(data: Any, loc: list[Any]) -> Any:
    for part in loc:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, (list, tuple)) and isinstance(part, int) and part < len(data):
            data = data[part]
        else:
            return None
    return data


def _strip(annotation: Any) -> tuple[Any, list[Any], bool]:
    """``annotation`` without ``| None`` and ``Annotated``: (type, its metadata, optional)."""
    metadata: list[Any] = []
    optional = False
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation, *extra = typing.get_args(annotation)
            metadata.extend(extra)
        elif typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in typing.get_args(annotation):
            optional = True
            (annotation,) = [a for a in typing.get_args(annotation) if a is not type(None)]
        else:
            return annotation, metadata, optional


def _flatten(metadata: list[Any]) -> list[Any]:
    out: list[Any] = []
    for m in metadata:
        out.extend(_flatten(list(m.metadata)) if isinstance(m, FieldInfo) else [m])
    return out


def bounds_text(metadata: list[Any]) -> str:
    """`` > 0``, `` >= 1``, `` in (0, 0.01]``, or "" without bounds."""
    low: tuple[str, Any] | None = None
    high: tuple[str, Any] | None = None
    for m in _flatten(metadata):
        if isinstance(m, annotated_types.Gt):
            low = ("(", m.gt)
        elif isinstance(m, annotated_types.Ge):
            low = ("[", m.ge)
        elif isinstance(m, annotated_types.Lt):
            high = (")", m.lt)
        elif isinstance(m, annotated_types.Le):
            high = ("]", m.le)
    if low and high:
        return f" in {low[0]}{low[1]:g}, {high[1]:g}{high[0]}"
    if low:
        return f" {'>' if low[0] == '(' else '>='} {low[1]:g}"
    if high:
        return f" {'<' if high[0] == ')' else '<='} {high[1]:g}"
    return ""


def expected(field: FieldInfo, value: Any) -> str:
    """What ``field`` takes, in words: ``a number > 0``, ``a list of 3 numbers in [-1, 1] or null``."""
    annotation, metadata, optional = _strip(field.annotation)
    text = _describe(annotation, [*metadata, *field.metadata], value)
    return text + (" or null" if optional else "")


def _describe(annotation: Any, metadata: list[Any], value: Any) -> str:
    if annotation is bool:
        return "true or false"
    if annotation is str:
        return "a non-empty string" + (" (quote a number meant as text)" if is_number(value) else "")
    if annotation is int:
        return f"an integer{bounds_text(metadata)}"
    if annotation is float:
        return f"a number{bounds_text(metadata)}"
    if typing.get_origin(annotation) is Literal:
        choices = typing.get_args(annotation)
        if all(isinstance(c, int) for c in choices) and not (is_number(value) and float(value).is_integer()):
            return "an integer"
        return f"one of {', '.join(map(str, choices))}"
    if typing.get_origin(annotation) is tuple:
        items = typing.get_args(annotation)
        item, item_meta, _ = _strip(items[0])
        noun = "integers" if item is int else "numbers"
        return f"a list of {len(items)} {noun}{bounds_text(item_meta)}"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        required = [k for k, f in annotation.model_fields.items() if f.is_required()]
        return "a mapping of keys" + (f" (with {', '.join(required)})" if required else "")
    if typing.get_origin(annotation) is list:
        item, item_meta, _ = _strip(typing.get_args(annotation)[0])
        shortest = [m.min_length for m in _flatten(metadata) if isinstance(m, annotated_types.MinLen)]
        if isinstance(item, type) and issubclass(item, BaseModel):
            required = [k for k, f in item.model_fields.items() if f.is_required()]
            what = "mappings" + (f" with {', '.join(required)}" if required else "")
        else:
            what = _describe(item, item_meta, None).replace("a number", "numbers").replace("an integer", "integers")
        return f"a list of {what}" + (f" (at least {shortest[0]})" if shortest else "")
    return getattr(annotation, "__name__", str(annotation))


def file_schema(model: type[BaseModel], title: str | None = None) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a file that ``model`` reads, for editors."""
    from pydantic import TypeAdapter

    schema = TypeAdapter(model).json_schema(mode="validation")
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, **({"title": title} if title else {})}


def parse_assignments(assignments: typing.Sequence[str], source: str) -> dict[str, Any]:
    """``{dotted.key: value}`` from ``["dotted.key=value", ...]`` (``--set``), each value read as YAML
    (``0.1``, ``true``, ``null``, ``[0.3, 0, 0.2]``); :class:`SchemaError` for a malformed one."""
    values: dict[str, Any] = {}
    problems: list[str] = []
    for text in assignments:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not all(key.split(".")):
            problems.append(f"{source}: {safe_name(text)}: expected dotted.key=value (e.g. motion.slide_speed=0.04)")
            continue
        try:
            values[key] = parse_yaml(raw, f"{source}: {safe_name(key)}")
        except SchemaError as exc:
            problems.extend(exc.lines)
    if problems:
        raise SchemaError(problems)
    return values


def set_dotted(data: dict[str, Any], values: dict[str, Any], source: str) -> dict[str, Any]:
    """A copy of ``data`` (nested mappings) with each ``dotted.key: value`` of ``values`` set (a
    section left out is created); :class:`SchemaError` where a key's section is not a mapping."""
    import copy

    out = copy.deepcopy(data)
    problems: list[str] = []
    for key, value in values.items():
        parts = key.split(".")
        holder = out
        for depth, part in enumerate(parts[:-1]):
            if holder.get(part) is None:
                holder[part] = {}
            if not isinstance(holder[part], dict):
                problems.append(f"{source}: {safe_name('.'.join(parts[: depth + 1]))}: not a section "
                                f"(set {safe_name(key)} as a whole)")
                break
            holder = holder[part]
        else:
            holder[parts[-1]] = value
    if problems:
        raise SchemaError(problems)
    return out


def is_number(value: Any) -> bool:
    """A finite int or float, not a bool (an integer too large for a float is not: 10**400)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def kind(value: Any) -> str:
    """``a list``, ``a string``, or the value itself, for ``got ...``."""
    if isinstance(value, list):
        return "a list"
    return "a string" if isinstance(value, str) else shown(value)
