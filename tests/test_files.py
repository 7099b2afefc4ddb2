"""Atomic writes (gazegoal.files): a write that fails keeps the file it would have replaced."""

import csv

import pytest

from gazegoal.files import write_atomic, write_csv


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
