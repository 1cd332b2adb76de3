"""The bare UR3 arm as MJCF, converted from example-robot-data's ``ur3_robot.urdf``.

MuJoCo reads neither ``package://`` URIs nor ``.dae`` meshes, so every mesh URI is rewritten to
the bare STL file name (the visual meshes point at the collision STLs too), a ``<mujoco>`` compiler
block is added (``meshdir`` at the STL folder, ``balanceinertia``, ``fusestatic`` off so that
``tool0``, ``ee_link`` and ``base_link`` survive), MuJoCo loads the URDF and saves it as MJCF.
That MJCF is then tidied: the dummy 1 cm cube on ``ee_link`` is dropped and the URDF's effort
limits (UR10 values) are removed from the joints; the UR3's own torque limits are
:data:`UR3_TORQUE_LIMITS`, which the scene puts on its actuators.

The result is cached on disk (``$NPMO_CACHE_DIR`` or ``~/.cache/npmo``), keyed by the URDF's
hash, the mesh folder and the MuJoCo version, so a warm load reads one small file.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import mujoco

from npmo.calibration.robot_model import JOINT_NAMES, UR3_TORQUE_LIMITS_NM, ur3_urdf_path

# The arm's joints from base to flange (the URDF's names, kept by MuJoCo), the UR3's torque
# limits and the URDF itself: one definition, in the robot model.
UR3_JOINTS: tuple[str, ...] = JOINT_NAMES
UR3_TORQUE_LIMITS: tuple[float, ...] = UR3_TORQUE_LIMITS_NM
# The arm's bodies (links that move, plus the static base and flange frames).
UR3_ARM_BODIES: tuple[str, ...] = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "ee_link",
    "tool0",
)
# UR3 joint torque limits (Nm); the URDF's effort limits are UR10 values.

_CONVERTER_VERSION = "1"  # bump when the conversion below changes


def ur3_mesh_dir() -> Path:
    return ur3_urdf_path().parent.parent / "meshes" / "ur3" / "collision"


def cache_dir() -> Path:
    """Where converted models are cached: ``$NPMO_CACHE_DIR`` or ``~/.cache/npmo``."""
    env = os.environ.get("NPMO_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "npmo"


def _cache_key(urdf_text: str, mesh_dir: Path) -> str:
    h = hashlib.sha256()
    for part in (_CONVERTER_VERSION, mujoco.__version__, str(mesh_dir), urdf_text):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def _urdf_for_mujoco(urdf_text: str, mesh_dir: Path) -> str:
    text = re.sub(r'filename="package://[^"]*?([^/"]+)\.(?:dae|stl|STL|DAE)"', r'filename="\1.stl"', urdf_text)
    compiler = (
        f'<mujoco><compiler meshdir="{mesh_dir}" balanceinertia="true" '
        'discardvisual="false" fusestatic="false"/></mujoco>'
    )
    text, n = re.subn(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1)
    if n != 1:
        raise ValueError("the URDF has no <robot> element")
    return text


def _tidy(mjcf: str) -> str:
    root = ET.fromstring(mjcf)
    bodies = {b.get("name"): b for b in root.iter("body")}
    for name in ("tool0", "ee_link", "base_link"):
        if name not in bodies:
            raise ValueError(f"the converted UR3 has no body {name!r} (fusestatic?)")
    ee = bodies["ee_link"]
    for g in list(ee.findall("geom")):
        ee.remove(g)  # the URDF's dummy 1 cm collision cube
    for j in root.iter("joint"):
        j.attrib.pop("actuatorfrcrange", None)  # UR10 effort limits
    names = [j.get("name") for j in root.iter("joint")]
    if tuple(names) != UR3_JOINTS:
        raise ValueError(f"unexpected UR3 joints {names}")
    return ET.tostring(root, encoding="unicode")


def convert_ur3_urdf(urdf_path: Path | None = None) -> str:
    """Convert the URDF to MJCF (no cache)."""
    urdf_path = Path(urdf_path) if urdf_path else ur3_urdf_path()
    mesh_dir = urdf_path.parent.parent / "meshes" / "ur3" / "collision"
    model = mujoco.MjModel.from_xml_string(_urdf_for_mujoco(urdf_path.read_text(), mesh_dir))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ur3.xml"
        mujoco.mj_saveLastXML(str(out), model)
        mjcf = out.read_text()
    return _tidy(mjcf)


def ur3_mjcf(use_cache: bool = True) -> str:
    """The bare UR3 as an MJCF string (base_link welded at the world origin, meshes by absolute
    ``meshdir``), from the disk cache when it holds this URDF and MuJoCo version."""
    urdf_path = ur3_urdf_path()
    mesh_dir = ur3_mesh_dir()
    key = _cache_key(urdf_path.read_text(), mesh_dir)
    path = cache_dir() / f"ur3_{key}.xml"
    if use_cache and path.is_file():
        return _cached_text(str(path))
    mjcf = convert_ur3_urdf(urdf_path)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".ur3_", suffix=".xml")
            with os.fdopen(fd, "w") as f:
                f.write(mjcf)
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache only costs the conversion next time
    return mjcf


@lru_cache(maxsize=4)
def _cached_text(path: str) -> str:
    return Path(path).read_text()
