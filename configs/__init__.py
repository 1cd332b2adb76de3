"""The shipped configuration files (``sim.yaml``, ``ur3_sr300.yaml``, the calibration configs), as
package data of ``npmo.configs``: :func:`config_path` finds them in a checkout and in an installed
wheel alike (``importlib.resources``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def config_path(name: str) -> Path:
    """The shipped config file ``name`` (e.g. ``"sim.yaml"``) on disk."""
    return Path(str(resources.files(__name__).joinpath(name)))
