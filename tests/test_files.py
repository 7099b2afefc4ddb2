"""Atomic writes (gazegoal.data.files): a write that fails keeps the file it would have replaced."""

import csv

import pytest

from gazegoal.data.files import no_room, set_aside, write_atomic, write_csv


def test_a_failed_write_keeps_the_old_file_and_a_finished_one_replaces_it(tmp_path):
    path = tmp_path / "rows" / "runs.csv"
    write_csv(path, [{"seed": 0, "success": 1}])

    def crash(tmp):
        tmp.write_text("seed,succ")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, crash)
    assert list(csv.DictReader(path.open())) == [{"seed": "0", "success": "1"}]
    write_csv(path, [{"seed": 0, "success": 1}, {"seed": 1, "success": 0}], ["seed", "success"])
    assert [row["seed"] for row in csv.DictReader(path.open())] == ["0", "1"]


def test_a_set_aside_takes_the_first_name_nothing_holds(tmp_path):
    path = tmp_path / "data.hdf5"
    path.write_bytes(b"unreadable")
    (tmp_path / "data.hdf5.unreadable").write_bytes(b"an earlier one")
    (tmp_path / "data.hdf5.unreadable.1").mkdir()
    (tmp_path / "data.hdf5.unreadable.2").symlink_to(tmp_path / "nowhere")  # a dangling link holds its name too
    told = []
    assert set_aside(path, ".unreadable", told.append) == tmp_path / "data.hdf5.unreadable.3" == told[0]
    assert not path.exists() and told[0].read_bytes() == b"unreadable"
    assert (tmp_path / "data.hdf5.unreadable").read_bytes() == b"an earlier one"


def test_no_room_names_the_limit_it_would_pass(tmp_path):
    assert no_room(tmp_path / "new.hdf5", 1000) == ""
    assert no_room(tmp_path / "new.hdf5", 2**62).endswith(("MB free", "(ulimit -f)"))
