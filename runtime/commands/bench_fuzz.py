"""``npmo bench fuzz``: the input fuzzing of ``tests/test_fuzz_inputs.py`` with a larger budget (registered by ``bench``).

The tests run in CI with 25 examples per format; here with ``--examples`` each, in a pytest
subprocess (hypothesis needs its runner), and the cases and failures per format are tabled from
hypothesis's statistics. A failure prints hypothesis's smallest failing input: a bug to fix.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

from ._common import UsageError, positive_int, refuse_existing, write_json

FUZZ_TESTS = Path(__file__).resolve().parents[2] / "tests" / "test_fuzz_inputs.py"
_TEST = re.compile(r"^tests/test_fuzz_inputs\.py::test_(\w+):")
_COUNTS = re.compile(r"(\d+) passing, (\d+) failing, and (\d+) invalid")


def register(what) -> None:
    p = what.add_parser("fuzz", help="fuzz every input format (scenario, pickle, configs, calibration, frames, "
                                     "checkpoints, command line) with a larger budget than CI",
                        description="Mutated and made-up inputs for every format npmo reads; each must be read or "
                                    "refused with the reader's own short error, never a traceback or a hang.")
    p.add_argument("--examples", type=positive_int, default=500, help="cases per format (default 500; CI runs 25)")
    p.add_argument("--json", metavar="OUT", help="cases and failures per format as JSON (never overwritten)")
    p.set_defaults(func=run)


def parse_statistics(text: str) -> dict[str, dict[str, int]]:
    """Per format (the test's name less ``test_``), its passing, failing and invalid cases, summed
    over hypothesis's phases."""
    out: dict[str, dict[str, int]] = {}
    current = None
    for line in text.splitlines():
        m = _TEST.match(line.strip())
        if m:
            current = m.group(1)
            out[current] = {"passing": 0, "failing": 0, "invalid": 0}
            continue
        c = _COUNTS.search(line)
        if c and current is not None:
            for key, value in zip(("passing", "failing", "invalid"), c.groups()):
                out[current][key] += int(value)
    return out


def run(args: argparse.Namespace) -> int:
    refuse_existing(args.json)
    if not FUZZ_TESTS.exists():
        raise UsageError(f"{FUZZ_TESTS}: not found (npmo bench fuzz runs from a checkout of the repository)")
    env = dict(os.environ, NPMO_FUZZ_EXAMPLES=str(args.examples))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--hypothesis-show-statistics",
           str(FUZZ_TESTS.relative_to(FUZZ_TESTS.parents[1]))]
    print(f"fuzzing with {args.examples} cases per format: {' '.join(cmd[2:])}", file=sys.stderr, flush=True)
    done = subprocess.run(cmd, cwd=FUZZ_TESTS.parents[1], env=env, capture_output=True, text=True)
    stats = parse_statistics(done.stdout)
    print(f"{'format':<22}{'cases':>8}{'failing':>9}{'invalid':>9}")
    for name, c in stats.items():
        print(f"{name:<22}{c['passing'] + c['failing']:>8}{c['failing']:>9}{c['invalid']:>9}")
    failed = done.returncode != 0
    print(f"{'failures found' if failed else 'no failure'}: pytest exit {done.returncode}")
    if failed:
        print(done.stdout[-6000:])
    if args.json:
        write_json(args.json, {"examples": args.examples, "formats": stats, "pytest_exit": done.returncode})
    return 1 if failed else 0
