"""The soak's figures and verdicts on synthetic sessions (growth from the warm session, leaked
descriptors and threads, recordings that fail verification), and two real dry runs in this
process whose rows carry what the soak reads (no timing is asserted)."""

from __future__ import annotations

import os

import pytest

from npmo.runtime import soak_bench
from npmo.runtime.rerun_cli import verify_recording
from npmo.runtime.soak_bench import (WARM_SESSIONS, format_soak, growth, open_descriptors,
                                     resident_mb, soak_verdict, summarise)


def _rows(rss: list[float], fds: list[int] | None = None, threads: list[int] | None = None,
          verified: list[bool] | None = None) -> list[dict]:
    n = len(rss)
    fds = fds or [12] * n
    threads = threads or [2] * n
    verified = verified or [True] * n
    return [{"session": k + 1, "seed": k + 1, "outcome": "solved", "wall_s": 1.0, "recording_bytes": 1000,
             "recording_verified": verified[k], "complaint": "", "rss_mb": rss[k], "open_fds": fds[k],
             "threads": threads[k]} for k in range(n)]


def test_growth_is_measured_from_the_warm_session():
    rss = [500.0 + 10 * k for k in range(WARM_SESSIONS)] + [600.0] * 20  # climbs while warming, then flat
    assert growth(rss) == pytest.approx((600.0 - rss[WARM_SESSIONS - 1]) / rss[WARM_SESSIONS - 1])
    assert growth(rss[:WARM_SESSIONS]) is None  # nothing after the warm session yet


def test_a_flat_soak_has_no_verdict():
    r = summarise(_rows([900.0] * 30), 3, 1, 10.0)
    assert soak_verdict(r) == [] and "flat: nothing leaked" in format_soak(r)


def test_growing_memory_leaked_descriptors_threads_and_bad_recordings_are_each_named():
    n = 30
    rss = [900.0] * WARM_SESSIONS + [900.0 + 5 * k for k in range(1, n - WARM_SESSIONS + 1)]  # +100 MiB: 11 %
    fds = [12] * (n - 1) + [15]
    threads = [2] * (n - 1) + [4]
    verified = [True] * (n - 1) + [False]
    problems = soak_verdict(summarise(_rows(rss, fds, threads, verified), 3, 1, 10.0))
    assert len(problems) == 4, problems
    assert "resident memory grew 11.1 %" in problems[0]
    assert problems[1].startswith("3 file descriptors more open") and problems[2] == "2 threads more alive"
    assert problems[3] == "1 recordings failed rerun rrd verify"


def test_a_missing_recording_is_not_verified(tmp_path):
    ok, complaint = verify_recording(str(tmp_path / "none.rrd"))
    assert not ok and complaint


def test_the_process_figures_are_read_from_proc():
    before = open_descriptors()
    with open(os.devnull):
        assert open_descriptors() == before + 1
    assert 10 < resident_mb() < 1e6


def test_two_real_sessions_leave_verified_recordings_and_their_figures():
    from npmo.runtime.config import DEFAULT_CONFIG_PATH, apply_overrides, load_config

    config = apply_overrides(load_config(DEFAULT_CONFIG_PATH), ["planner.budget_seconds=0.2"])
    r = soak_bench.run_soak(2, 2, config, first_seed=1)
    assert r["sessions"] == 2 and r["recordings_verified"] == 2, r["results"]
    assert all(row["recording_bytes"] > 0 and row["rss_mb"] > 0 and row["open_fds"] > 0 for row in r["results"])
    assert r["rss_growth"] is None  # two sessions: nothing after the warm one to compare
