"""Benchmarks that stream their episodes to a journal (npmo.journal): an interrupted run resumes to
the JSON an uninterrupted one writes, shards merge to it, and a journal of another run is refused
in one line."""

from __future__ import annotations

import json

import pytest

from npmo.journal import Journal, JournalError, Shard, merge, read
from npmo.runtime.cli import main
from test_parallel import without_timings

ABLATION = ["bench", "ablation", "--rows", "greedy", "mcts-heuristic", "--objects", "5", "10", "--instances", "2",
            "--budget-nodes", "40", "--workers", "1"]
RUN_ONLY = ("provenance", "engine", "resumed", "journal", "load_average", "merged_from")  # how, where and when: not results


def results_of(path) -> dict:
    data = json.loads(path.read_text())
    return without_timings({k: v for k, v in data.items() if k not in RUN_ONLY})


def journal_lines(path) -> list[str]:
    return path.read_text().splitlines()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "ablation.json"
    assert main(ABLATION + ["--json", str(out)]) == 0
    return out


def test_a_run_streams_one_line_per_episode(uninterrupted):
    lines = journal_lines(uninterrupted.with_name("ablation.episodes.jsonl"))
    header = json.loads(lines[0])
    assert header["identity"]["benchmark"] == "ablation" and header["shard"] == "1/1"
    keys = [json.loads(line)["key"] for line in lines[1:]]
    assert sorted(keys) == sorted(f"{row}/{k}" for row in ("greedy", "mcts-heuristic") for k in range(4))


def test_an_interrupted_run_resumes_to_the_same_json(uninterrupted, tmp_path, capsys):
    out = tmp_path / "ablation.json"
    journal = tmp_path / "ablation.episodes.jsonl"
    whole = journal_lines(uninterrupted.with_name("ablation.episodes.jsonl"))
    # killed after three episodes, in the middle of writing the fourth
    journal.write_text("\n".join(whole[:4]) + "\n" + whole[4][: len(whole[4]) // 2])
    assert main(ABLATION + ["--json", str(out)]) == 2  # a journal is there: not silently restarted
    assert "--resume" in capsys.readouterr().err
    assert main(ABLATION + ["--json", str(out), "--resume"]) == 0
    assert results_of(out) == results_of(uninterrupted)
    lines = journal_lines(journal)
    assert len(lines) == len(whole) and lines[:4] == whole[:4]  # the torn line cut off, its episode run again
    assert json.loads(out.read_text())["resumed"] is True


def test_shards_merge_to_the_unsharded_json(uninterrupted, tmp_path):
    parts = []
    for index in (1, 2, 3):
        out = tmp_path / f"part{index}.json"
        assert main(ABLATION + ["--json", str(out), "--shard", f"{index}/3"]) == 0
        assert not out.exists()  # a shard writes only its journal
        parts.append(str(out.with_name(f"part{index}.episodes.jsonl")))
    merged = tmp_path / "merged.json"
    assert main(["bench", "merge", "--json", str(merged), *parts[:2]]) == 2  # one shard missing
    assert not merged.exists()
    assert main(["bench", "merge", "--json", str(merged), *parts]) == 0
    assert results_of(merged) == results_of(uninterrupted)


def test_resuming_with_other_options_is_refused_in_one_line(uninterrupted, tmp_path, capsys):
    out = tmp_path / "ablation.json"
    journal = tmp_path / "ablation.episodes.jsonl"
    journal.write_text("\n".join(journal_lines(uninterrupted.with_name("ablation.episodes.jsonl"))[:3]) + "\n")
    other = [a if a != "40" else "41" for a in ABLATION]
    assert main(other + ["--json", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "belongs to another run: budget_nodes was 40, now 41" in err
    assert main(ABLATION + ["--json", str(out), "--resume", "--shard", "1/2"]) == 2
    assert "shard 1/1" in capsys.readouterr().err
    assert main(ABLATION + ["--json", str(tmp_path / "none.json"), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert not out.exists()


def test_a_damaged_line_is_named(tmp_path):
    path = tmp_path / "j.episodes.jsonl"
    with Journal.create(str(path), {"benchmark": "x"}) as journal:
        journal.append("a", {"v": 1})
        journal.append("b", {"v": 2})
    lines = journal_lines(path)
    path.write_text("\n".join([lines[0], "{not json", lines[2]]) + "\n")
    with pytest.raises(JournalError, match="line 2: not a journal line"):
        read(str(path))
    path.write_text("\n".join([lines[0], lines[1], lines[1].replace("1", "7")]) + "\n")
    with pytest.raises(JournalError, match="job a appears twice with different results"):
        read(str(path))
    path.write_text('{"some": "json"}\n')
    with pytest.raises(JournalError, match="not an npmo benchmark journal"):
        read(str(path))


def test_a_journal_never_overwrites_and_never_takes_a_job_twice(tmp_path):
    path = tmp_path / "j.episodes.jsonl"
    journal = Journal.create(str(path), {"benchmark": "x"})
    journal.append("a", 1)
    with pytest.raises(JournalError, match="finished twice"):
        journal.append("a", 1)
    journal.close()
    with pytest.raises(JournalError, match="exists"):
        Journal.create(str(path), {"benchmark": "x"})
    assert read(str(path))[1] == {"a": 1}


def test_shards_split_every_job_exactly_once():
    shards = [Shard(i, 4) for i in range(1, 5)]
    for position in range(50):
        assert sum(s.takes(position) for s in shards) == 1
    for bad in ("0/3", "4/3", "1", "a/b", "1/0", "-1/2"):
        with pytest.raises(ValueError, match="I/N"):
            Shard.parse(bad)


def test_merging_journals_of_two_runs_is_refused(tmp_path):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    Journal.create(str(a), {"benchmark": "x", "seed": 1}).close()
    Journal.create(str(b), {"benchmark": "x", "seed": 2}).close()
    with pytest.raises(JournalError, match="seed was 2, now 1; merge only the shards of one run"):
        merge([str(a), str(b)])


def test_a_non_finite_figure_is_stored_as_the_final_json_holds_it(tmp_path):
    from npmo.journal import run_with_journal
    from npmo.parallel import Engine

    path = tmp_path / "j.episodes.jsonl"
    with Journal.create(str(path), {"benchmark": "x"}) as journal:
        done = run_with_journal(float, [("a", "nan"), ("b", "2.5")], Engine(workers=1), journal)
    assert done == {"a": None, "b": 2.5}
    assert read(str(path))[1] == {"a": None, "b": 2.5}
