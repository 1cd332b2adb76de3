"""Fuzzing every input format a user hands npmo (issue 17, item 7): the scenario YAML, the
SceneMover pickle, the runtime config, the hand-eye config, the calibration file, frame recordings,
checkpoints and the command line. Each input, mutated from a valid one or made up, is read or
refused with the reader's own error, whose message names the file and says what is wrong in short
lines: never another exception, never a traceback, never a hang (hypothesis's deadline).

Fixed seeds (``derandomize``) and a small budget keep CI fast; ``NPMO_FUZZ_EXAMPLES`` raises it
(``npmo bench fuzz``)."""

from __future__ import annotations

import io
import os
import pickle
import shutil
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("NPMO_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=5000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])
MAX_LINES = 40  # a file with many problems lists each on its line
MAX_LINE = 800  # characters: a line of a message, however large the value it quotes (a list of known keys is long)

# values a careless or hostile file might hold anywhere
WEIRD = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=10**15), st.integers(max_value=-1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30),
    st.text(alphabet=st.sampled_from("\x1b\n\r\t\x00[]{}:&*!|>'\"#%@`"), max_size=20),
    st.lists(st.integers(), max_size=5), st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    st.just("x" * 5000), st.just(10**400), st.just(1e300), st.just(1e-300), st.just(-0.0),
)


def assert_one_line_error(exc: BaseException, path: Path | str | None) -> None:
    """The reader's error as a user sees it: short lines, naming the file, no traceback."""
    text = str(exc)
    assert text.strip(), f"{type(exc).__name__} with no message"
    lines = text.splitlines()
    assert len(lines) <= MAX_LINES, f"{len(lines)} lines"
    assert all(len(line) <= MAX_LINE for line in lines), max(lines, key=len)[:200]
    assert "Traceback" not in text
    if path is not None:
        assert str(path) in lines[0] or Path(path).name in lines[0], lines[0][:200]


def _mutate_tree(doc, data, depth: int = 0):
    """``doc`` with one value somewhere inside (drawn by ``data``) replaced, deleted or given a twin."""
    if isinstance(doc, dict) and doc and depth < 6:
        key = data.draw(st.sampled_from(sorted(doc, key=str)))
        action = data.draw(st.sampled_from(["into", "replace", "delete", "unknown"]))
        out = dict(doc)
        if action == "into" and isinstance(doc[key], (dict, list)) and doc[key]:
            out[key] = _mutate_tree(doc[key], data, depth + 1)
        elif action == "delete":
            del out[key]
        elif action == "unknown":
            out[data.draw(st.text(min_size=1, max_size=8))] = data.draw(WEIRD)
        else:
            out[key] = data.draw(WEIRD)
        return out
    if isinstance(doc, list) and doc and depth < 6:
        k = data.draw(st.integers(0, len(doc) - 1))
        out = list(doc)
        out[k] = _mutate_tree(doc[k], data, depth + 1) if data.draw(st.booleans()) else data.draw(WEIRD)
        return out
    return data.draw(WEIRD)


def _mutate_text(text: str, data) -> str:
    """``text`` with a few characters cut, doubled or replaced, or cut short."""
    for _ in range(data.draw(st.integers(1, 3))):
        if not text:
            break
        i = data.draw(st.integers(0, len(text) - 1))
        j = min(len(text), i + data.draw(st.integers(0, 40)))
        how = data.draw(st.sampled_from(["cut", "double", "insert", "truncate"]))
        if how == "cut":
            text = text[:i] + text[j:]
        elif how == "double":
            text = text[:j] + text[i:j] + text[j:]
        elif how == "insert":
            text = text[:i] + data.draw(st.text(max_size=10)) + text[i:]
        else:
            text = text[:i]
    return text


def _yaml_dump(doc) -> str:
    try:
        return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)
    except (yaml.YAMLError, OverflowError, ValueError):  # a value YAML cannot write: write it as text
        return repr(doc)


def _mutated_yaml(valid: str, data) -> str:
    if data.draw(st.booleans()):
        return _yaml_dump(_mutate_tree(yaml.safe_load(valid), data))
    return _mutate_text(valid, data)


def _read_or_refused(read, path: Path, error: type[BaseException], named: bool = True) -> None:
    """``read(path)`` reads it, or refuses it with ``error`` in short lines (naming the file, where ``named``)."""
    try:
        read(path)
    except error as exc:
        assert_one_line_error(exc, path if named else None)


def _read_mutated_yaml(tmp_path: Path, data, valid: str, read, error: type[BaseException]) -> None:
    """``valid`` mutated, written to a file and given to ``read``: read, or refused with ``error``."""
    path = tmp_path / "fuzz.yaml"
    path.write_text(_mutated_yaml(valid, data))
    _read_or_refused(read, path, error)


# -- the formats --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scenario_text(tmp_path_factory) -> str:
    from npmo.policies.generator import generate_problems
    from npmo.policies.scenario_yaml import write_scenario

    path = tmp_path_factory.mktemp("scenario") / "s.yaml"
    write_scenario(path, generate_problems(3, 1, 1))
    return path.read_text()


@FUZZ
@given(data=st.data())
def test_scenario_yaml(tmp_path, scenario_text, data):
    from npmo.policies.instance_files import read_instances
    from npmo.policies.problem import ProblemError

    _read_mutated_yaml(tmp_path, data, scenario_text, read_instances, ProblemError)


@FUZZ
@given(data=st.data())
def test_scenemover_pickle(tmp_path, data):
    from npmo.policies.instance_files import read_instances
    from npmo.policies.problem import ProblemError

    path = tmp_path / "fuzz.pkl"
    fixture = (REPO / "tests" / "fixtures" / "scenemover_format_sample.pkl").read_bytes()
    if data.draw(st.booleans()):  # the fixture's bytes, flipped and cut
        raw = bytearray(fixture)
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        raw = raw[:data.draw(st.integers(1, len(raw)))]
        path.write_bytes(bytes(raw))
    else:  # plain data of the wrong shape, pickled
        value = data.draw(st.recursive(WEIRD, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                      st.dictionaries(st.text(max_size=6), inner,
                                                                                      max_size=4)), max_leaves=20))
        try:
            path.write_bytes(pickle.dumps(value))
        except (RecursionError, OverflowError):
            return
    _read_or_refused(read_instances, path, ProblemError)


@FUZZ
@given(data=st.data())
def test_runtime_config(tmp_path, data):
    from npmo.runtime.config import ConfigError, load_config

    _read_mutated_yaml(tmp_path, data, (REPO / "configs" / "sim.yaml").read_text(), load_config, ConfigError)


@FUZZ
@given(data=st.data())
def test_workcell_config(tmp_path, data):
    from npmo.runtime.config import ConfigError, load_config

    _read_mutated_yaml(tmp_path, data, (REPO / "configs" / "ur3_sr300.yaml").read_text(), load_config, ConfigError)


@FUZZ
@given(data=st.data())
def test_handeye_config(tmp_path, data):
    from npmo.calibration.handeye_config import ConfigError, load_config

    _read_mutated_yaml(tmp_path, data, (REPO / "configs" / "calibration-sim.yaml").read_text(),
                       lambda path: load_config(str(path)), ConfigError)


@pytest.fixture(scope="module")
def calibration_text(tmp_path_factory) -> str:
    from npmo.calibration.calibration_file import write_calibration

    from test_config import _calibration  # a plausible calibration, as the config tests build it

    path = tmp_path_factory.mktemp("calibration") / "cal.yaml"
    write_calibration(str(path), _calibration())
    return path.read_text()


@FUZZ
@given(data=st.data())
def test_calibration_file(tmp_path, calibration_text, data):
    from npmo.calibration.calibration_file import load_calibration
    from npmo.calibration.errors import CalibrationError

    _read_mutated_yaml(tmp_path, data, calibration_text, lambda path: load_calibration(str(path)), CalibrationError)


@pytest.fixture(scope="module")
def frame_recording(tmp_path_factory) -> Path:
    from test_frame_file import write

    path = tmp_path_factory.mktemp("frames") / "a.frames"
    write(path, n=2)
    return path


@FUZZ
@given(data=st.data())
def test_frame_recording(tmp_path, frame_recording, data):
    from npmo.drivers.frame_file import FrameFileError, read_frame_file

    path = tmp_path / "fuzz.frames"
    if path.exists():
        shutil.rmtree(path)
    shutil.copytree(frame_recording, path)
    texts = sorted(p for p in path.rglob("*") if p.suffix in (".json", ".jsonl", ".yaml", ".txt"))
    victim = data.draw(st.sampled_from(texts)) if texts else None
    if victim is not None:
        victim.write_text(_mutate_text(victim.read_text(), data))
    pngs = sorted(path.rglob("*.png"))
    if pngs and data.draw(st.booleans()):
        png = data.draw(st.sampled_from(pngs))
        raw = png.read_bytes()
        png.write_bytes(raw[:data.draw(st.integers(0, len(raw)))])
    _read_or_refused(read_frame_file, path, FrameFileError, named=False)


@FUZZ
@given(data=st.data())
def test_checkpoint(tmp_path, data):
    """A safetensors file with a fuzzed header (format, config, meta, extra as any JSON or none),
    fuzzed tensors, optionally cut short; and a pickle of fuzzed contents (npmo 0.1's format)."""
    import json

    import torch
    from safetensors.torch import save_file

    from npmo.policies.network import CHECKPOINT_FORMAT, load_checkpoint

    path = tmp_path / "fuzz.safetensors"
    json_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(),
                                         st.text(max_size=8)),
                               lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                               max_leaves=10)
    header = {key: json.dumps(data.draw(json_values)) for key in ("config", "meta", "extra") if data.draw(st.booleans())}
    header["format"] = data.draw(st.sampled_from([CHECKPOINT_FORMAT, "other", ""]))
    names = data.draw(st.lists(st.sampled_from(["net/head.weight", "extra/0", "x", "meta/a"]), max_size=3, unique=True))
    tensors = {name: torch.zeros(data.draw(st.integers(0, 4))) for name in names}
    save_file(tensors, str(path), metadata=header)
    if data.draw(st.booleans()):
        raw = path.read_bytes()
        path.write_bytes(raw[:data.draw(st.integers(0, len(raw)))])
    if data.draw(st.booleans()):  # npmo 0.1's pickle format instead: refused by name, never unpickled
        value = data.draw(st.recursive(WEIRD, lambda inner: st.lists(inner, max_size=3), max_leaves=6))
        buf = io.BytesIO()
        try:
            torch.save(value, buf)
        except (OverflowError, RecursionError, RuntimeError):
            return
        path.write_bytes(buf.getvalue())
    _read_or_refused(load_checkpoint, path, ValueError)


OPTIONS = st.sampled_from(["--objects", "--seed", "--count", "--planner", "--budget-seconds", "--index", "-o",
                           "--json", "--instances", "--states", "--set", "--help-me", "--"])
VALUES = st.one_of(st.sampled_from(["-1", "0", "1", "3", "nan", "inf", "-inf", "1e300", "9" * 400, "", " ", "greedy",
                                    "mcts", "x\x1b[31m", "/dev/null", "/dev/full", "/nonexistent/dir/out.json",
                                    "planner.name=greedy", "planner.budget_seconds=-1", "a=b=c"]),
                   st.text(max_size=8))


@settings(max_examples=EXAMPLES, deadline=20000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(command=st.sampled_from([["plan"], ["generate"], ["stats"], ["bench", "grid"], ["config", "schema"]]),
       tokens=st.lists(st.one_of(OPTIONS, VALUES), max_size=6))
def test_command_line(command, tokens, capsys, tmp_path_factory):
    from npmo.runtime.cli import main

    argv = command + tokens
    if command == ["plan"] and "--objects" not in tokens and "--instances" not in tokens:
        argv += ["--objects", "2"]
    if command == ["bench", "grid"]:
        argv += ["--instances", "1", "--states", "1", "--objects", "2"]
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cli"))  # whatever it writes stays in a fresh folder
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage errors, --help
        code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(here)
    err = capsys.readouterr().err  # (capsys gathers across examples: each reads and clears it)
    assert code in (0, 1, 2), (argv, code, err[-500:])
    assert "Traceback" not in err, (argv, err[-2000:])
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip()]
        assert 1 <= len(lines) <= MAX_LINES and all(len(line) <= MAX_LINE for line in lines), (argv, err[-500:])


def test_the_fuzz_bench_reads_hypothesis_statistics():
    from npmo.runtime.commands.bench_fuzz import parse_statistics

    text = """tests/test_fuzz_inputs.py::test_checkpoint:

  - during reuse phase (0.01 seconds):
    - 2 passing, 0 failing, and 0 invalid test cases
  - during generate phase (2.19 seconds):
    - 25 passing, 1 failing, and 3 invalid test cases
tests/test_fuzz_inputs.py::test_command_line:
    - 7 passing, 0 failing, and 0 invalid test cases
"""
    assert parse_statistics(text) == {"checkpoint": {"passing": 27, "failing": 1, "invalid": 3},
                                      "command_line": {"passing": 7, "failing": 0, "invalid": 0}}
