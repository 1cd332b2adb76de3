"""Read and write instance files in the SceneMover pickle format (grid-world.md).

A file is a pickled list of dicts, one per instance, with the keys

- ``pos``, ``target``: int64 arrays (25, 2), the initial and target cells of the 25 slots;
- ``cstate``, ``tstate``: int64 arrays (25,), the initial and target rotation bins;
- ``shape``: a list of 25 lists of ``(a, b)`` int tuples; the non-empty ones are the objects,
  the empty ones padding (zero pose) and not objects;
- ``wall``: a list of ``(x, y)`` int tuples;
- ``actions``: a list of ``(slot, primitive)`` pairs (an expert's moves, else empty).

The grid is 64 x 64. Object i of a :class:`Problem` read from a file has slot ``problem.slots[i]``
(the index of its non-empty shape) and the name ``f"object {slot}"``; ``actions`` become
``problem.expert_actions`` with object indices instead of slots. Writing does the reverse. The
format has no place for names or the cell size: writing drops them, reading gives
``object <slot>`` and the default cell size. Keys other than the seven above are ignored on read.

Files are unpickled with a restricted unpickler that admits only the numpy globals an array
needs (written by numpy 1.x or 2.x), so a hostile file cannot run code; everything malformed
raises :class:`InstanceFileError` with one line naming the file, instance and slot.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from npmo.quoting import shown

from .instance_errors import InstanceFileError, as_problem_list, problem_with_labels, read_bytes, write_new_file
from .problem import DEFAULT_GRID_SIZE, Problem

SLOTS = 25
GRID_SIZE = DEFAULT_GRID_SIZE  # the format's grid is always 64 x 64
KEYS = ("pos", "target", "cstate", "tstate", "shape", "wall", "actions")
PICKLE_PROTOCOL = 4

__all__ = ["read_scenemover", "write_scenemover", "InstanceFileError", "SLOTS"]

# (module, name) pairs an instance pickle may refer to: numpy arrays, scalars and dtypes, from
# numpy 1.x (numpy.core) and 2.x (numpy._core), and the builtins pickle protocol 2 uses for them.
_ALLOWED_GLOBALS = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("_codecs", "encode"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("__builtin__", "set"),
    ("__builtin__", "frozenset"),
    ("copy_reg", "_reconstructor"),
    ("copyreg", "_reconstructor"),
    ("builtins", "object"),
    ("__builtin__", "object"),
}


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in _ALLOWED_GLOBALS or (module == "numpy.dtypes" and name.endswith("DType")):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refers to {module}.{name}, which an instance file may not contain")


# -- reading -------------------------------------------------------------------------------------


def _load(path) -> object:
    data = read_bytes(path)
    if not data:
        raise InstanceFileError(path, "empty file")
    try:
        return _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except EOFError:
        raise InstanceFileError(path, "truncated pickle (the data ends early)") from None
    except pickle.UnpicklingError as exc:
        text = str(exc)
        if "truncated" in text:
            raise InstanceFileError(path, f"truncated pickle ({text})") from None
        if text.startswith("refers to"):
            raise InstanceFileError(path, f"not an instance file: it {text}") from None
        raise InstanceFileError(path, f"not a pickle ({text})") from None
    except MemoryError:
        raise InstanceFileError(path, "not a pickle (it asks for more memory than there is)") from None
    except Exception as exc:  # noqa: BLE001 - arbitrary bytes make the unpickler fail in many ways
        raise InstanceFileError(path, f"not a pickle ({type(exc).__name__}: {exc})") from None


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _array(path, k: int, key: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as an array of ``shape`` (any dtype: the slots' entries are checked one by one)."""
    try:
        arr = value if isinstance(value, np.ndarray) else np.asarray(value)
    except Exception:  # noqa: BLE001 - ragged lists and the like
        raise InstanceFileError(path, f"{key!r}: expected an int64 array {shape}, got {type(value).__name__}", instance=k) from None
    if arr.shape != shape:
        raise InstanceFileError(path, f"{key!r}: expected an int64 array of shape {shape}, got shape {arr.shape}", instance=k)
    return arr


def _slot_ints(path, k: int, key: str, arr: np.ndarray, s: int) -> list[int]:
    values = np.atleast_1d(arr[s]).tolist()
    for v in values:
        if not _is_int(v):
            raise InstanceFileError(
                path, f"{key!r}: expected integers, got {shown(v)} (in an array of dtype {arr.dtype})", instance=k, obj=f"slot {s}"
            )
    return [int(v) for v in values]


def _int_pairs(path, k: int, key: str, value, obj: str | None = None) -> list[tuple[int, int]]:
    what = f"{key!r}" if obj is None else "shape"
    if not isinstance(value, (list, tuple)):
        raise InstanceFileError(path, f"{what}: expected a list of (int, int) pairs, got {type(value).__name__}", instance=k, obj=obj)
    pairs = []
    for j, item in enumerate(value):
        if isinstance(item, np.ndarray):
            item = item.tolist() if item.ndim == 1 else item
        if not (isinstance(item, (list, tuple)) and len(item) == 2 and _is_int(item[0]) and _is_int(item[1])):
            raise InstanceFileError(path, f"{what}: entry {j}: expected an (int, int) pair, got {shown(item)}", instance=k, obj=obj)
        pairs.append((int(item[0]), int(item[1])))
    return pairs


def _instance(path, k: int, raw) -> Problem:
    if not isinstance(raw, dict):
        raise InstanceFileError(path, f"expected a dict with keys {', '.join(KEYS)}, got {type(raw).__name__}", instance=k)
    missing = [key for key in KEYS if key not in raw]
    if missing:
        raise InstanceFileError(path, f"missing key{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))}", instance=k)
    pos = _array(path, k, "pos", raw["pos"], (SLOTS, 2))
    target = _array(path, k, "target", raw["target"], (SLOTS, 2))
    cstate = _array(path, k, "cstate", raw["cstate"], (SLOTS,))
    tstate = _array(path, k, "tstate", raw["tstate"], (SLOTS,))
    shapes_raw = raw["shape"]
    if not isinstance(shapes_raw, (list, tuple)):
        raise InstanceFileError(path, f"'shape': expected a list of {SLOTS} shapes, got {type(shapes_raw).__name__}", instance=k)
    if len(shapes_raw) != SLOTS:
        raise InstanceFileError(path, f"'shape': expected {SLOTS} shapes (padded), got {len(shapes_raw)}", instance=k)
    slots, shapes = [], []
    for s, shape in enumerate(shapes_raw):
        cells = _int_pairs(path, k, "shape", shape, obj=f"slot {s}")
        if cells:
            slots.append(s)
            shapes.append(tuple(cells))
    if not slots:
        raise InstanceFileError(path, "no objects (every shape is empty)", instance=k)
    walls = _int_pairs(path, k, "wall", raw["wall"])
    actions_raw = raw["actions"]
    if not isinstance(actions_raw, (list, tuple)):
        raise InstanceFileError(path, f"'actions': expected a list of (slot, primitive) pairs, got {type(actions_raw).__name__}", instance=k)
    index_of = {s: i for i, s in enumerate(slots)}
    actions = []
    for j, (s, p) in enumerate(_int_pairs(path, k, "actions", actions_raw)):
        if s not in index_of:
            raise InstanceFileError(path, f"'actions': entry {j}: slot {s} holds no object", instance=k)
        if not 0 <= p < 5:
            raise InstanceFileError(path, f"'actions': entry {j}: primitive {p} outside 0..4", instance=k, obj=f"slot {s}")
        actions.append((index_of[s], p))
    initial, goal = [], []
    for s in slots:
        x, y = _slot_ints(path, k, "pos", pos, s)
        (r,) = _slot_ints(path, k, "cstate", cstate, s)
        initial.append((x, y, r))
        x, y = _slot_ints(path, k, "target", target, s)
        (r,) = _slot_ints(path, k, "tstate", tstate, s)
        goal.append((x, y, r))
    return problem_with_labels(
        path,
        k,
        tuple(f"slot {s}" for s in slots),
        shapes=tuple(shapes),
        initial=tuple(initial),
        target=tuple(goal),
        walls=tuple(walls),
        grid_size=GRID_SIZE,
        names=tuple(f"object {s}" for s in slots),
        slots=tuple(slots),
        expert_actions=tuple(actions),
    )


def read_scenemover(path: str | Path) -> list[Problem]:
    """The instances of a SceneMover pickle, as :class:`Problem` values (see the module doc)."""
    data = _load(path)
    if not isinstance(data, (list, tuple)):
        raise InstanceFileError(path, f"expected a list of instances, got {type(data).__name__}")
    if not data:
        raise InstanceFileError(path, "holds no instances (an empty list)")
    return [_instance(path, k, raw) for k, raw in enumerate(data)]


# -- writing -------------------------------------------------------------------------------------


def _record(path, k: int, problem: Problem) -> dict:
    if problem.grid_size != GRID_SIZE:
        raise InstanceFileError(
            path, f"the grid is {problem.grid_size} x {problem.grid_size}, but the SceneMover format is {GRID_SIZE} x {GRID_SIZE}", instance=k
        )
    n = problem.num_objects
    if n > SLOTS:
        raise InstanceFileError(path, f"{n} objects, but the SceneMover format holds at most {SLOTS}", instance=k)
    slots = problem.slots
    for i, s in enumerate(slots):
        if not 0 <= s < SLOTS:
            raise InstanceFileError(path, f"slot {s} outside 0..{SLOTS - 1}", instance=k, obj=f"object {i} ({problem.names[i]})")
    if len(set(slots)) != n:
        raise InstanceFileError(path, f"two objects share a slot (slots {list(slots)})", instance=k)
    pos = np.zeros((SLOTS, 2), dtype=np.int64)
    target = np.zeros((SLOTS, 2), dtype=np.int64)
    cstate = np.zeros(SLOTS, dtype=np.int64)
    tstate = np.zeros(SLOTS, dtype=np.int64)
    shape: list[list[tuple[int, int]]] = [[] for _ in range(SLOTS)]
    for i, s in enumerate(slots):
        x, y, r = problem.initial[i]
        pos[s] = (x, y)
        cstate[s] = r
        x, y, r = problem.target[i]
        target[s] = (x, y)
        tstate[s] = r
        shape[s] = [(int(a), int(b)) for a, b in problem.shapes[i]]
    return {
        "pos": pos,
        "target": target,
        "cstate": cstate,
        "tstate": tstate,
        "shape": shape,
        "wall": [(int(x), int(y)) for x, y in problem.walls],
        "actions": [(int(slots[o]), int(p)) for o, p in problem.expert_actions],
    }


def write_scenemover(path: str | Path, problems, *, overwrite: bool = False) -> None:
    """Write ``problems`` (a list of :class:`Problem`, or one) as a SceneMover pickle.

    Object i goes to slot ``problem.slots[i]`` (0..N-1 unless the problem came with slots); as
    the file lists objects by slot, reading it back gives them in increasing slot order. An
    existing file is replaced only with ``overwrite=True``; otherwise :class:`InstanceFileError`.
    """
    items = as_problem_list(path, problems)
    records = [_record(path, k, p) for k, p in enumerate(items)]
    write_new_file(path, pickle.dumps(records, protocol=PICKLE_PROTOCOL), overwrite=overwrite)
