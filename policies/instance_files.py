"""Instance files by extension: SceneMover pickles (``.pkl``, ``.pickle``) and YAML scenarios
(``.yaml``, ``.yml``).

:func:`read_instances` and :func:`write_instances` pick the format from the file's extension
(case-insensitive). Every malformed input raises :class:`InstanceFileError` (a
:class:`~npmo.policies.problem.ProblemError`) with one line naming the file, the instance and the
object. Nothing the user gave is overwritten: writing to an existing path needs ``overwrite=True``.
"""

from __future__ import annotations

from pathlib import Path

from .instance_errors import InstanceFileError
from .problem import Problem
from .scenario_yaml import read_scenario, write_scenario
from .scenemover_io import read_scenemover, write_scenemover

__all__ = ["InstanceFileError", "read_instances", "write_instances", "instance_format", "EXTENSIONS"]

EXTENSIONS = {".pkl": "scenemover", ".pickle": "scenemover", ".yaml": "yaml", ".yml": "yaml"}


def instance_format(path: str | Path) -> str:
    """``"scenemover"`` or ``"yaml"`` for ``path``'s extension; :class:`InstanceFileError` otherwise."""
    suffix = Path(path).suffix.lower()
    try:
        return EXTENSIONS[suffix]
    except KeyError:
        what = f"extension {suffix!r}" if suffix else "no extension"
        raise InstanceFileError(
            path, f"unknown instance file type ({what}; expected .pkl or .pickle for SceneMover, .yaml or .yml for a scenario)"
        ) from None


def read_instances(path: str | Path) -> list[Problem]:
    """The problems in an instance file, read by its extension."""
    if instance_format(path) == "scenemover":
        return read_scenemover(path)
    return read_scenario(path)


def write_instances(path: str | Path, problems, *, overwrite: bool = False) -> None:
    """Write ``problems`` (a list of :class:`Problem`, or one) in the format of ``path``'s extension.

    Raises :class:`InstanceFileError` where the file exists and ``overwrite`` is false (the file is
    left untouched), or where the problems do not fit the format (e.g. more than 25 objects or a
    grid other than 64 x 64 for a SceneMover pickle).
    """
    if instance_format(path) == "scenemover":
        write_scenemover(path, problems, overwrite=overwrite)
    else:
        write_scenario(path, problems, overwrite=overwrite)
