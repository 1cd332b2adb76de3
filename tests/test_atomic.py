"""Outputs are written whole or not at all, and never over an existing file (issue 17, item 4)."""

import os

import pytest

from npmo.atomic import save_new_figure, write_new, write_new_text


def test_a_new_file_is_written_and_no_temporary_file_is_left(tmp_path):
    write_new_text(tmp_path / "a.json", "{}")
    assert (tmp_path / "a.json").read_text() == "{}"
    assert os.listdir(tmp_path) == ["a.json"]


def test_an_existing_file_is_never_replaced(tmp_path):
    (tmp_path / "a.json").write_text("mine")
    with pytest.raises(FileExistsError):
        write_new_text(tmp_path / "a.json", "theirs")
    assert (tmp_path / "a.json").read_text() == "mine"
    assert os.listdir(tmp_path) == ["a.json"]


def test_a_writer_failing_half_way_leaves_nothing(tmp_path):
    def half(tmp: str) -> None:
        with open(tmp, "w") as f:
            f.write("half a file")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        write_new(tmp_path / "a.json", half)
    assert os.listdir(tmp_path) == []


def test_a_figure_keeps_the_format_of_its_name(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    save_new_figure(fig, tmp_path / "p.png", dpi=30)
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["p.png"]
