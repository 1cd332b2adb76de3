"""The real-robot path imports no simulator: its modules, and ``npmo run`` / ``check-hardware`` /
``capture-target`` / ``calibrate handeye`` up to their parsers, in a process where ``mujoco``
and ``npmo.sim_backend`` cannot be imported (:mod:`no_simulator`). The commands end to end at
the emulated workcell are checked the same way in ``test_workcell_run.py``."""

from __future__ import annotations

import pytest

from no_simulator import run_npmo, run_python, simulator_imports

# Every module ``npmo run``, ``check-hardware``, ``capture-target --config`` and
# ``calibrate handeye --workcell`` import, at the top or inside their workcell functions.
REAL_ROBOT_MODULES = (
    "npmo.runtime.cli",
    "npmo.runtime.assembly",
    "npmo.runtime.workcell_session",
    "npmo.runtime.workcell_calibration",
    "npmo.runtime.workcell_config",
    "npmo.runtime.cycle",
    "npmo.runtime.recording",
    "npmo.runtime.operator_console",
    "npmo.runtime.commands.run",
    "npmo.runtime.commands.check_hardware",
    "npmo.runtime.commands.capture_target",
    "npmo.runtime.commands.calibrate",
    "npmo.drivers.ur_rtde_arm",
    "npmo.drivers.realsense_camera",
    "npmo.drivers.recorded_camera",
    "npmo.drivers.frame_file",
    "npmo.perception.pipeline",
    "npmo.perception.camera_pose",
    "npmo.calibration.calibration_file",
    "npmo.calibration.procedure",
)


def test_the_real_robot_modules_import_without_the_simulator():
    done = run_python(f"import importlib\nfor m in {REAL_ROBOT_MODULES!r}:\n    importlib.import_module(m)\n")
    assert done.returncode == 0, done.stderr
    assert simulator_imports(done.stderr) == [], done.stderr


@pytest.mark.parametrize("command", [("run",), ("check-hardware",), ("capture-target",), ("calibrate", "handeye")])
def test_the_real_robot_commands_parse_without_the_simulator(command):
    done = run_npmo(*command, "--help")
    assert done.returncode == 0, done.stderr
    assert "usage: npmo" in done.stdout
    assert simulator_imports(done.stderr) == [], done.stderr


def test_the_blocker_catches_a_simulator_import():
    """The check is live: a module that imports the simulator at its top fails here."""
    done = run_python("import npmo.runtime.sim_session\n")
    assert done.returncode != 0 and "is blocked" in done.stderr
    assert "npmo.sim_backend" in simulator_imports(done.stderr)
