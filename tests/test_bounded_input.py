"""What a file or the command line gives is bounded before anything walks it (issue 17): the one
quoting function (``npmo.quoting.shown``), the YAML loader's size, alias and depth bounds, the
regular-file check, and object names refused at load when they are no label.

The alias bombs here have 7 levels of 9 (4.8 million values once expanded, a 34 MB repr): far past
the bound, yet small enough that a reader without it fails these tests in seconds rather than
filling the memory (the 9-level "billion laughs" of the issue builds gigabytes)."""

import os
import subprocess
import sys
import threading
import time

import pytest

from npmo.calibration.calibration_file import load_calibration
from npmo.calibration.errors import CalibrationError
from npmo.policies.instance_errors import InstanceFileError
from npmo.policies.scenario_yaml import read_scenario
from npmo.runtime.config import ConfigError, load_config
from npmo.schema import SchemaError, read_yaml, shown

LEVELS = 7
SLOW_S = 5.0  # a hang check, not a benchmark: the bounded readers take milliseconds
LONGEST_MESSAGE = 300

SCENARIO = """objects:
  - name: box1
    rect: [2, 2]
    initial: [10, 10, 0]
    target: [20, 20, 0]
"""


def bomb(levels: int = LEVELS) -> str:
    """YAML anchors l0..l{levels-1}, each a list of 9 aliases of the one before."""
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def _one_line(message: str) -> str:
    assert "\n" not in message and "\r" not in message and "\x1b" not in message, message
    assert len(message) < LONGEST_MESSAGE, message[:400]
    return message


def _refused(read, path, error=Exception) -> str:
    start = time.perf_counter()
    with pytest.raises(error) as exc:
        read(path)
    assert time.perf_counter() - start < SLOW_S
    return _one_line(str(exc.value))


def _write(tmp_path, text: str, name: str = "x.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- the quoting function ----------------------------------------------------------------------


class _Leaf:
    """A value that counts how often it is quoted."""

    calls = 0

    def __repr__(self) -> str:
        _Leaf.calls += 1
        return "leaf"


def test_shown_of_an_alias_bomb_visits_a_bounded_number_of_values():
    value: list = [_Leaf()] * 9
    for _ in range(5):
        value = [value] * 9  # 9 ** 6 leaves, each list shared as an alias shares it
    _Leaf.calls = 0
    start = time.perf_counter()
    text = shown(value)
    assert time.perf_counter() - start < SLOW_S
    assert len(text) <= 80 and text.endswith("...]")
    assert _Leaf.calls <= 300  # 3 levels of 6 at most, not the 531441 leaves


def test_shown_escapes_control_characters_and_cuts_what_is_long():
    text = shown("a\x1b[31mred\nline2")
    assert text == "'a\\x1b[31mred\\nline2'" and "\x1b" not in text and "\n" not in text
    assert len(shown("x" * 2_000_000)) <= 80
    assert len(shown({f"key{i}": "v" * 1000 for i in range(100_000)})) <= 80
    assert len(shown(10 ** 5000)) <= 80  # repr refuses an integer of more than 4300 digits
    assert len(shown(b"\x00" * 1_000_000)) <= 80 and "\x00" not in shown(b"\x00" * 10)
    assert shown("fast") == "'fast'" and shown([0, 0, 161]) == "[0, 0, 161]"


# -- alias bombs, deep nesting, merge keys -----------------------------------------------------------


def test_an_alias_bomb_in_the_runtime_config_is_one_line(tmp_path):
    path = _write(tmp_path, bomb() + f"planner:\n  name: *l{LEVELS - 1}\n")
    message = _refused(load_config, path, ConfigError)
    assert message == f"{path}: too large once its aliases are expanded (over 100000 values)"


def test_an_alias_bomb_in_a_scenario_is_one_line(tmp_path):
    path = _write(tmp_path, bomb() + f"grid_size: *l{LEVELS - 1}\n" + SCENARIO)
    message = _refused(read_scenario, path, InstanceFileError)
    assert message == f"{path}: too large once its aliases are expanded (over 100000 values)"


def test_an_alias_bomb_in_a_calibration_file_is_one_line(tmp_path):
    path = _write(tmp_path, bomb() + f"created: *l{LEVELS - 1}\n")
    message = _refused(load_calibration, str(path), CalibrationError)
    assert message == f"{path}: too large once its aliases are expanded (over 100000 values)"


def test_merging_one_mapping_many_times_is_bounded(tmp_path):
    keys = ", ".join(f"k{i}: 0" for i in range(3000))
    path = _write(tmp_path, f"base: &base {{{keys}}}\nplanner: {{<<: [{', '.join(['*base'] * 3000)}]}}\n")
    message = _refused(load_config, path, ConfigError)
    assert "too large once its aliases are expanded" in message


def test_nesting_deeper_than_64_levels_is_one_line(tmp_path):
    path = _write(tmp_path, "planner:\n  name: " + "[" * 100 + "]" * 100 + "\n")
    assert _refused(load_config, path, ConfigError) == f"{path}: nested deeper than 64 levels"


def test_a_number_python_cannot_hold_is_one_line(tmp_path):
    path = _write(tmp_path, "planner:\n  budget_nodes: " + "1" * 5000 + "\n")
    assert "not valid YAML" in _refused(read_yaml, path, SchemaError)


def test_a_file_over_8_mb_is_refused_before_parsing(tmp_path):
    path = _write(tmp_path, "#" * 8_000_001 + "\n")
    assert _refused(read_yaml, path, SchemaError) == f"{path}: larger than 8 MB"


# -- long values and names ------------------------------------------------------------------------


def test_a_2_mb_planner_name_is_quoted_short(tmp_path):
    path = _write(tmp_path, "planner:\n  name: " + "x" * 2_000_000 + "\n")
    message = _refused(load_config, path, ConfigError)
    assert message.startswith(f"{path}: planner.name: unknown planner 'xxx")


def test_an_escape_code_in_a_setting_is_refused_escaped(tmp_path):
    path = _write(tmp_path, 'planner:\n  name: "a\\x1b[31mred\\nline2"\n')
    message = _refused(load_config, path, ConfigError)
    assert message == (f"{path}: planner.name: expected one line of printable text (no control characters), "
                       "got 'a\\x1b[31mred\\nline2'")


@pytest.mark.parametrize("name, why", [
    ('"box\\x1b[31m"', "'box\\x1b[31m' is not one line of printable text"),
    ('"two\\nlines"', "'two\\nlines' is not one line of printable text"),
    ("x" * 2_000_000, "longer than 64 characters (2000000)"),
], ids=["escape", "newline", "2 MB"])
def test_an_object_name_that_is_no_label_is_refused_at_load(tmp_path, name, why):
    path = _write(tmp_path, SCENARIO.replace("box1", name))
    message = _refused(read_scenario, path, InstanceFileError)
    assert message.startswith(f"{path}: instance 0: objects[0]: 'name': {why}"), message


# -- what is not a regular file ----------------------------------------------------------------------


def _without_blocking(read, path):
    """``read(path)``'s error in a thread; a read blocked on the FIFO is released (a writer opens and
    closes it) and the test fails."""
    outcome: list = []

    def attempt():
        try:
            read(path)
            outcome.append("read")
        except Exception as exc:  # noqa: BLE001 - the test looks at it
            outcome.append(exc)

    thread = threading.Thread(target=attempt, daemon=True)
    thread.start()
    thread.join(SLOW_S)
    if thread.is_alive():
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        thread.join(SLOW_S)
        pytest.fail(f"reading {path} blocked")
    assert outcome and isinstance(outcome[0], Exception), outcome
    return _one_line(str(outcome[0]))


@pytest.mark.parametrize("reader", [read_yaml, load_config, read_scenario], ids=["read_yaml", "config", "scenario"])
def test_a_fifo_is_not_a_regular_file(tmp_path, reader):
    path = tmp_path / "fifo.yaml"
    os.mkfifo(path)
    assert _without_blocking(reader, path) == f"{path}: not a regular file"


def test_a_device_is_not_a_regular_file():
    assert _without_blocking(read_yaml, "/dev/null") == "/dev/null: not a regular file"
    # /dev/zero would never end: read in a child, with a time and a memory limit
    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
            "from npmo.schema import SchemaError, read_yaml\n"
            "from npmo.policies.scenario_yaml import read_scenario\n"
            "from npmo.policies.instance_errors import InstanceFileError\n"
            "for read in (read_yaml, read_scenario):\n"
            "    try: read('/dev/zero')\n"
            "    except (SchemaError, InstanceFileError) as exc: print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.splitlines() == ["/dev/zero: not a regular file"] * 2, out.stderr[-2000:]


def test_an_integer_too_large_for_a_float_is_one_line_where_a_string_is_wanted(tmp_path):
    """Found by fuzzing: 10**400 where the calibration file wants its date raised OverflowError
    while the message was written (``is_number``)."""
    from npmo.schema import is_number

    assert not is_number(10**400) and is_number(10**15)
    path = _write(tmp_path, "created: " + "1" + "0" * 400 + "\n")
    with pytest.raises(CalibrationError) as exc:
        load_calibration(str(path))
    message = str(exc.value)
    assert all(line.startswith(f"{path}: ") for line in message.splitlines())  # one line per problem
    assert f"{path}: created: expected a non-empty string, got <an integer of 1329 bits>" in message.splitlines()
