"""A regular wheel works outside the repository (issue 18): it is built from this checkout,
installed into a new virtual environment (its dependencies taken from this environment's
site-packages through a .pth file, so nothing is downloaded), and its ``npmo`` runs a dry run from
a folder that is not the checkout: the configs, the weights and the code all come from the wheel."""

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(args, cwd, timeout=600, env=None) -> subprocess.CompletedProcess:
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    return done


def test_the_wheel_installs_into_a_new_environment_and_runs_a_dry_run_outside_the_repository(tmp_path):
    wheels = tmp_path / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                  str(REPO)], cwd=tmp_path)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = wheels.glob("npmo-*.whl")

    venv = tmp_path / "venv"
    assert _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path).returncode == 0
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp_path).stdout.strip())
    # The dependencies, from this environment: its site-packages as a path, and the hooks of its .pth
    # files (cmeel's adds placo and pinocchio) but the one that maps the checkout's editable npmo.
    ours = Path(sysconfig.get_paths()["purelib"])
    (site / "00-dependencies.pth").write_text(f"{ours}\n")  # .pth files run in name order: this path first
    for pth in ours.glob("*.pth"):
        if "npmo" not in pth.name:
            (site / pth.name).write_text(pth.read_text())
    installed = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                      str(wheel)], cwd=tmp_path)
    assert installed.returncode == 0, installed.stderr[-2000:]

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env.update(MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), MPLBACKEND="Agg")
    where = _run([str(python), "-c", "import importlib, npmo, npmo.configs; "
                  "n = importlib.import_module('npmo.policies.planners.network_policy'); "
                  "print(npmo.__file__); print(npmo.configs.config_path('sim.yaml')); print(n.WEIGHTS_DIR)"],
                 cwd=tmp_path, env=env).stdout.split()
    assert all(Path(p).is_relative_to(venv) for p in where), where
    assert Path(where[1]).is_file() and (Path(where[2]) / "ppo_il.safetensors").is_file()

    npmo = str(venv / "bin" / "npmo")
    assert _run([npmo, "--version"], cwd=tmp_path, env=env).stdout.startswith("npmo ")
    dry = _run([npmo, "sim", "--objects", "3", "--seed", "1", "--budget-seconds", "0.5"], cwd=tmp_path, env=env)
    assert "npmo sim: generated, 3 objects, seed 1" in dry.stdout and str(where[1]) in dry.stdout, dry.stdout[-2000:]
    assert dry.returncode in (0, 1), dry.stderr[-2000:]  # 0 solved, 1 an honest fault: either ran from the wheel
