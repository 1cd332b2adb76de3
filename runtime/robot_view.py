"""The UR3 in a recording: example-robot-data's URDF (meshes and all) logged once, its joints
animated on ``arm_time`` from the measured joint angles.

rerun's URDF loader (0.41) names one transform frame per link. Two things tie them to the
recording's ``world`` (the robot's ``base`` frame, REP 103): the URDF's own root link is called
``world`` too, so it is renamed (``URDF_ROOT``) where the model is written out for rerun; and the
URDF root carries ``base_link``, which is ``base`` turned by pi about z (calibration/robot_model.py),
so a static transform from the recording's ``tf#/world`` to that root turns it by pi.
"""

from __future__ import annotations

import atexit
import functools
import os
import re
import shutil
import tempfile

import numpy as np
import rerun as rr

ENTITY = "world/robot"
URDF_ROOT = "ur3_mount"  # the URDF's root link, renamed from "world" (the recording's own frame name)
ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")


@functools.lru_cache(maxsize=1)
def urdf_for_rerun() -> str:
    """Path of the UR3 URDF as rerun reads it: mesh paths absolute, the root link renamed; written
    once per process to a private temporary folder (rerun's loader reads a file, not a string)."""
    from npmo.calibration.robot_model import ur3_package_root, ur3_urdf_path

    text = ur3_urdf_path().read_text()
    text = text.replace("package://", str(ur3_package_root()) + "/").replace('"world"', f'"{URDF_ROOT}"')
    # one shape per link: the collision STLs drawn as the visuals (2 MB; the COLLADA visuals are 7 MB and
    # some of their instances name geometry the files lack, which the viewer reports), no second copy
    text = re.sub(r"<collision>.*?</collision>", "", text, flags=re.S)
    text = re.sub(r"meshes/ur3/visual/(\w+)\.dae", r"meshes/ur3/collision/\1.stl", text)
    folder = tempfile.mkdtemp(prefix="npmo-ur3-")
    atexit.register(shutil.rmtree, folder, True)  # removed when the process ends
    path = os.path.join(folder, "ur3.urdf")
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(text)
    return path


@functools.lru_cache(maxsize=1)
def _arm_joints() -> tuple:
    """The six arm joints of the URDF, in the controller's order (q0 .. q5)."""
    from rerun.urdf import UrdfTree

    by_name = {j.name: j for j in UrdfTree.from_file_path(urdf_for_rerun()).joints()}
    return tuple(by_name[name] for name in ARM_JOINTS)


def log_robot_model(rec: rr.RecordingStream) -> None:
    """The UR3's links (static), placed in ``world`` (the base frame)."""
    rec.log(f"{ENTITY}/mount", rr.Transform3D(rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=np.pi),
                                               parent_frame="tf#/world", child_frame=URDF_ROOT), static=True)
    rec.log_file_from_path(urdf_for_rerun(), entity_path_prefix=ENTITY, static=True)


def log_joint_angles(rec: rr.RecordingStream, arm_time: rr.TimeColumn, q: np.ndarray) -> None:
    """The arm posed at every measured sample: ``q`` (m, 6) in radians, at ``arm_time``."""
    for joint, values in zip(_arm_joints(), np.asarray(q, dtype=np.float64).T):
        rec.send_columns(f"{ENTITY}/joints/{joint.name}", indexes=[arm_time],
                         columns=joint.compute_transform_columns(values, clamp=False))


def log_pose(rec: rr.RecordingStream, q: np.ndarray) -> None:
    """The arm at ``q`` (6 angles, rad) at the recording's current time (the cycle timeline shows
    the arm where each push left it; ``arm_time`` has every sample through ``log_joint_angles``)."""
    for joint, value in zip(_arm_joints(), np.asarray(q, dtype=np.float64).reshape(-1)):
        rec.log(f"{ENTITY}/pose/{joint.name}", joint.compute_transform(float(value), clamp=False))
