"""npmo's own rerun checks: ``npmo replay --verify`` and the quiet environment they run in (rerun's
analytics disabled in a folder of npmo's environment, the user's configuration untouched)."""

import json
import sys
from pathlib import Path

import rerun as rr

from npmo.runtime.cli import main
from npmo.runtime.rerun_cli import CONFIG_FOLDER, quiet_environment, verify_recording


def _recording(path: Path) -> Path:
    stream = rr.RecordingStream("npmo-test")
    stream.save(str(path))
    stream.log("a", rr.TextLog("hello"))
    stream.flush()
    stream.disconnect()
    return path


def test_the_checks_run_with_analytics_disabled_in_npmos_folder_only():
    env = quiet_environment()
    home = Path(env["XDG_CONFIG_HOME"])
    assert home == Path(sys.prefix) / CONFIG_FOLDER
    assert json.loads((home / "rerun" / "analytics.json").read_text())["analytics_enabled"] is False


def test_replay_verify_says_intact_or_damaged_in_one_line(tmp_path, capsys):
    good = _recording(tmp_path / "good.rrd")
    assert main(["replay", str(good), "--verify"]) == 0
    assert capsys.readouterr().out.strip().endswith("intact (rerun rrd verify)")
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"RRF2" + bytes(range(256)) * 4)
    assert main(["replay", str(bad), "--verify"]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "damaged" in out[0] and "Welcome" not in out[0]
    ok, complaint = verify_recording(str(bad))
    assert not ok and complaint
