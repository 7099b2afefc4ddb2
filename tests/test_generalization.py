"""The generalisation study's analysis (gazegoal.study.generalization, gazegoal.study.generalization_page): the
expert rule picks the regions, G1 and G2 pair within and across regions, and train/report.py
writes the page and its figure beside the first study's."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

from gazegoal.study.generalization import (RELATIVE, chosen_gaze, comparisons, drop, expert_verdict, success_by_region,
                                           usable_regions)
from gazegoal.study.study import load_episode_rows, write_run

ROOT = Path(__file__).resolve().parents[1]
RATES = {("gaze", "train"): 0.9, ("none", "train"): 0.9, ("gaze", "y-4cm"): 0.8, ("none", "y-4cm"): 0.3,
         ("gaze", "arms-6cm"): 0.5, ("none", "arms-6cm"): 0.5}


def simulated(results: Path, seeds: int = 5, episodes: int = 50) -> None:
    """gaze and none on OpenCap with demo goals: alike in training, gaze far ahead in y-4cm."""
    rng = np.random.default_rng(0)
    for (setting, region), rate in RATES.items():
        for seed in range(seeds):
            rows = [{"task": "OpenCap", "setting": setting, "goal_source": "demo", "seed": seed, "episode": i,
                     "initial_state": 1_000_000 + i, "success": bool(rng.random() < rate),
                     "subtasks_done": (i + seed) % 3,
                     "steps": 100, "region": region, "distance": {"train": 0, "y-4cm": 4, "arms-6cm": 6}[region],
                     "start_subtask": 0} for i in range(episodes)]
            write_run(results, rows, {"task": "OpenCap", "setting": setting, "goal_source": "demo", "seed": seed,
                                      "run": f"run-{setting}-{seed}", "kept_epoch": 99, "select_success": 1.0,
                                      "select_progress": 1.0}, region)


def expert_table(folder: Path) -> None:
    """The expert masters y-4cm (100 of 100) but not arms-6cm (90 of 100)."""
    (folder / "expert").mkdir(parents=True)
    with (folder / "expert" / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, ["task", "region", "seed", "success"])
        writer.writeheader()
        writer.writerows({"task": "OpenCap", "region": region, "seed": s, "success": int(s >= failures)}
                         for region, failures in (("train", 0), ("y-4cm", 0), ("arms-6cm", 10)) for s in range(100))


def test_g1_and_g2_in_the_regions_the_expert_masters(tmp_path):
    simulated(tmp_path)
    expert_table(tmp_path)
    rows = load_episode_rows(tmp_path)  # the expert's folder is not a task's: not read as episodes
    assert {r["region"] for r in rows} == {"train", "y-4cm", "arms-6cm"}
    with (tmp_path / "expert" / "episodes.csv").open() as fh:
        assert usable_regions(list(csv.DictReader(fh)), "OpenCap") == ["y-4cm"]
    g1, g2 = comparisons(rows, "OpenCap", "demo", ["y-4cm"])
    assert (g1.hypothesis, g1.region, g1.interval.seeds) == ("G1", "y-4cm", 5)
    assert 0.35 < g1.interval.mean < 0.65 and g1.verdict == g1.holm_verdict == "supported"
    inside = np.mean([r["success"] for r in rows if r["region"] == "train" and r["setting"] == "gaze"]) - np.mean(
        [r["success"] for r in rows if r["region"] == "train" and r["setting"] == "none"])
    assert np.isclose(g2.interval.mean, g1.interval.mean - inside), "G2: the outside difference less the inside one"
    none_drop, gaze_drop = (drop(rows, "OpenCap", "demo", setting, "y-4cm") for setting in ("none", "gaze"))
    assert 0.45 < none_drop.mean < 0.75 and gaze_drop.mean < 0.2, "none falls far outside, gaze little"
    assert np.isclose(none_drop.mean - gaze_drop.mean, g2.interval.mean), "G2 is the difference of the drops"
    (even,) = [c for c in comparisons(rows, "OpenCap", "demo", ["arms-6cm"]) if c.hypothesis == "G1"]
    assert even.verdict == "undetermined"


def test_the_expert_rule_reads_each_region_against_the_training_region():
    """An expert that fails 5 of 100 in training may fail 10 outside, not 11; an expert that masters
    training may fail 5, not 6; and a region is refused early once no training rate can save it."""
    rows = [{"task": "OpenCap", "region": region, "seed": s, "success": int(s >= failures)}
            for region, failures in (("train", 5), ("y-2cm", 10), ("y-4cm", 11)) for s in range(100)]
    assert usable_regions(rows, "OpenCap") == ["y-2cm"]
    assert [expert_verdict(95, 100, 100, 100), expert_verdict(94, 100, 100, 100)] == ["yes", "no"]
    assert expert_verdict(80, 100, 95, 95) == "no", "20 failures where training, 5 seeds left, can fail at most 5"
    assert expert_verdict(40, 50, 50, 50) == "open (50 of 100 seeds)"
    assert usable_regions([r for r in rows if r["region"] != "train"], "OpenCap") == [], "no reference, no region"


def test_the_relative_input_is_chosen_on_selection_and_compared_in_g4():
    """The relative input is chosen where its selection successes, summed exactly over the seeds both
    inputs have, beat the absolute one's (a tie keeps gaze), and only once it has all the design's
    seeds; G4 pairs it with gaze in each region."""
    def runs(relative: list[str], task: str = "MoveFlask") -> list[dict]:
        return [{"task": task, "setting": setting, "goal_source": "demo", "seed": seed, "select_success": score,
                 "select_progress": "1"} for setting, scores in (("gaze", ["0.7", "0.8", "0.9"]), (RELATIVE, relative))
                for seed, score in enumerate(scores)]

    assert chosen_gaze(runs(["0.8", "0.8", "0.9"]), "MoveFlask") == RELATIVE
    assert chosen_gaze(runs(["0.9", "0.7", "0.8"]), "MoveFlask") == "gaze", "a tie keeps the absolute input"
    assert chosen_gaze(runs(["1.0", "1.0"]), "MoveFlask") == "gaze", "2 of MoveFlask's 3 seeds: the choice waits"
    assert chosen_gaze(runs(["0.8", "0.8", "0.9"], "OpenCap"), "OpenCap") == "gaze", "3 of OpenCap's 5 seeds"
    assert chosen_gaze(runs([]), "MoveFlask") == "gaze"

    rows = [{"task": "OpenCap", "setting": setting, "goal_source": "demo", "seed": seed, "episode": i,
             "initial_state": i, "success": success, "region": "y-4cm", "start_subtask": 0}
            for seed in range(3) for i in range(10) for setting, success in ((RELATIVE, i < 8), ("gaze", i < 3))]
    (g4,) = [c for c in comparisons(rows, "OpenCap", "demo", ["y-4cm"]) if c.hypothesis == "G4"]
    assert np.isclose(g4.interval.mean, 0.5) and g4.interval.seeds == 3


def test_report_writes_the_generalisation_page_beside_the_study(tmp_path):
    study, generalization = tmp_path / "results", tmp_path / "results-generalization"
    simulated(study, seeds=1, episodes=5)  # the first study's folder, which report.py is pointed at
    simulated(generalization, seeds=3)
    expert_table(generalization)
    report = [sys.executable, str(ROOT / "train" / "report.py"), "--results", str(study), "--headline", ""]
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"{generalization / 'README.md'}: " in result.stdout
    page = (generalization / "README.md").read_text()
    assert "evaluated but not used (the rule says no, or has not decided): arms-6cm" in page
    assert "G1-G3 take `gaze`" in page
    assert "the choice waits for `gaze relative` on all 5 training seeds (0 so far)" in page
    (g1,) = [line for line in page.splitlines() if line.startswith("| G1") and "| y-4cm |" in line]
    assert "(interim: 3 of 5 seeds)" in g1
    assert not [line for line in page.splitlines() if line.startswith("| G") and "arms-6cm" in line]
    assert (generalization / "opencap-demo-distance.png").stat().st_size > 0
    from_start = load_episode_rows(generalization)
    for setting in ("gaze", "none"):  # mid-task starts that end with every sub-task done stay out of the means
        write_run(generalization, [r | {"subtasks_done": 2, "start_subtask": 1} for r in from_start
                                   if (r["setting"], r["seed"], r["region"]) == (setting, 0, "train")],
                  {"task": "OpenCap", "setting": setting, "goal_source": "demo", "seed": 0, "run": f"run-{setting}-0",
                   "kept_epoch": 99, "select_success": 1.0, "select_progress": 1.0}, start_subtask=1)
    assert subprocess.run(report, capture_output=True, text=True, check=False).returncode == 0
    (in_train, *_) = success_by_region(load_episode_rows(generalization), "OpenCap", "demo", "gaze")
    assert in_train["subtasks_done"] == np.mean([r["subtasks_done"] for r in from_start
                                                 if (r["setting"], r["region"]) == ("gaze", "train")])
    table = (generalization / "README.md").read_text().split("Sub-tasks done per episode")[1].splitlines()
    for setting in ("gaze", "none"):
        (row,) = [line for line in table[:6] if line.startswith(f"| {setting} |")]
        for region, cell in zip(("train", "y-4cm", "arms-6cm"), row.strip("| ").split(" | ")[1:], strict=True):
            done = [r["subtasks_done"] for r in from_start if (r["setting"], r["region"]) == (setting, region)]
            assert cell == f"{np.mean(done):.2f}", f"{setting} in {region}: the mean of its rows from the first state"


def test_the_study_lists_its_runs_in_one_order_whatever_order_they_finished_in(tmp_path):
    import csv

    from gazegoal.study.study import write_run

    for setting, seed in (("none", 1), ("gaze", 1), ("none", 0), ("gaze", 0), ("none", 1)):
        write_run(tmp_path, [], {"task": "OpenCap", "setting": setting, "goal_source": "demo", "seed": seed, "run": "r"})
    with open(tmp_path / "OpenCap" / "runs.csv", newline="") as fh:
        listed = [(r["setting"], r["seed"]) for r in csv.DictReader(fh)]
    assert listed == [("gaze", "0"), ("gaze", "1"), ("none", "0"), ("none", "1")]


def test_r1_pools_each_seeds_mid_task_starts_and_the_page_shows_them_apart(tmp_path):
    """R1 pairs gaze and none at each start sub-task, pools a seed's episodes over the starts, and
    takes the interval over the seeds that have every start; the page gives it a section of its own."""
    from gazegoal.study.generalization import mid_task
    from gazegoal.study.generalization_page import write_generalization_page

    rates = {("gaze", 1): 0.8, ("none", 1): 0.4, ("gaze", 2): 0.6, ("none", 2): 0.6}
    for (setting, k), rate in rates.items():
        for seed in range(4 if k == 1 else 3):  # seed 3 has no start at sub-task 2 yet
            rows = [{"task": "WrapCandy", "setting": setting, "goal_source": "demo", "seed": seed, "episode": i,
                     "initial_state": i, "success": i < rate * 10, "subtasks_done": k, "steps": 50,
                     "distance": 0, "start_subtask": k} for i in range(10)]
            write_run(tmp_path, rows, {"task": "WrapCandy", "setting": setting, "goal_source": "demo", "seed": seed,
                                       "run": f"r-{setting}-{seed}"}, start_subtask=k)
    rows = load_episode_rows(tmp_path)
    r1 = mid_task(rows, "WrapCandy", "demo")
    assert (r1.hypothesis, r1.interval.seeds) == ("R1", 3), "the seeds with both starts"
    assert np.isclose(r1.interval.mean, (0.4 + 0.0) / 2), "gaze - none pooled over sub-tasks 1 and 2"
    assert np.isclose(r1.interval.low, 0.2) and np.isclose(r1.interval.high, 0.2) and r1.verdict == "supported"
    assert mid_task(rows, "WrapCandy", "learned") is None and mid_task(rows, "OpenCap", "demo") is None
    write_generalization_page(tmp_path)
    page = (tmp_path / "README.md").read_text()
    assert "### WrapCandy, demo goals, from mid-task starts" in page
    assert "| gaze | 32/40 (0.65-0.90), 4 seeds | 18/30 (0.42-0.75), 3 seeds |" in page, "each start pooled over its seeds"
    (row,) = [line for line in page.splitlines() if line.startswith("| R1")]
    assert "| 3 | +0.200 |" in row and "(interim: 3 of 5 seeds)" in row
    assert "### WrapCandy, demo goals\n" not in page, "no start-of-task rows, no start-of-task section"


def test_a_seeds_episodes_from_the_start_and_from_mid_task_are_kept_apart():
    """The same test demo's episode from its first state and from a sub-task boundary share their
    episode number and initial state; each start is a run of its own, not a repeated episode."""
    import pytest

    from gazegoal.study.study import successes

    def row(start_subtask: int, success: bool) -> dict:
        return {"task": "OpenCap", "setting": "gaze", "goal_source": "demo", "seed": 0, "episode": 0,
                "initial_state": 7, "success": success, "region": "train", "start_subtask": start_subtask}

    rows = [row(0, True), row(1, False)]
    assert successes(rows, "OpenCap", "gaze", "demo") == {0: {(0, 7): True}}
    assert successes(rows, "OpenCap", "gaze", "demo", "train", 1) == {0: {(0, 7): False}}
    with pytest.raises(ValueError, match="seed 0: episode 0 from sub-task 1 in train appears twice"):
        successes([*rows, row(1, True)], "OpenCap", "gaze", "demo", "train", 1)


def test_g3_compares_gaze_with_the_horizon_chosen_under_each_goal_source(tmp_path):
    """G3's fixed horizon is chosen on the selection rollouts for demo goals and on the validation
    demos' rollouts with learned goals (a run row's own score, kept by a later evaluation of the same
    run and dropped for another), once every horizon has all its seeds, and the page names a tie the
    rule broke; G3 pairs gaze with it."""
    from fractions import Fraction

    from gazegoal.study.generalization_page import fixed_choice
    from gazegoal.study.study import FIXED, best_fixed, load_runs, write_validation_score

    def run(horizon: str, seed: int, select: str, **more) -> dict:
        return {"task": "OpenCap", "setting": horizon, "goal_source": "learned", "seed": seed, "run": f"r{seed}",
                "select_success": select, "select_progress": "1", **more}

    for horizon, select, valid in zip(FIXED, ("0.9", "0.5", "0.6"), (Fraction(1, 5), Fraction(2, 5), Fraction(7, 10))):
        for seed in range(5):
            write_validation_score(tmp_path, run(horizon, seed, select), valid, Fraction(1))
    write_run(tmp_path, [], run(FIXED[2], 0, "0.6", evaluated_on="cpu B"))  # its test-set evaluation, after
    write_validation_score(tmp_path, run(FIXED[2], 0, "0.6", evaluated_on="cpu C"), Fraction(7, 10), Fraction(1))
    write_run(tmp_path, [], run(FIXED[2], 1, "0.6", run="trained again"))  # another policy under the same seed
    rows = {(r["setting"], r["seed"]): r for r in load_runs(tmp_path)}
    assert rows[FIXED[2], "0"]["evaluated_on"] == "cpu B" and rows[FIXED[2], "0"]["valid_success"] == "7/10", \
        "a validation run again keeps the test evaluation's row but for its score"
    assert rows[FIXED[2], "1"]["valid_success"] == "", "another run folder's score is not kept"
    assert best_fixed(list(rows.values()), "OpenCap") == FIXED[0], "demo goals: the selection's choice"
    fixed, how = fixed_choice(list(rows.values()), "OpenCap", "learned")
    assert fixed is None and "on all 5 training seeds (4 so far)" in how, "chosen once every seed has run"
    write_validation_score(tmp_path, run(FIXED[2], 1, "0.6", run="trained again"), Fraction(7, 10), Fraction(1))
    fixed, how = fixed_choice(load_runs(tmp_path), "OpenCap", "learned")
    assert fixed == FIXED[2] and f"is `{FIXED[2]}`" in how, "learned goals: their own validation's choice"
    assert "scored the same" not in how, "no tie, none named"
    tied = [r | {"select_success": "1.0"} if r["setting"] != FIXED[1] else r for r in load_runs(tmp_path)]
    fixed, how = fixed_choice(tied, "OpenCap", "demo")
    assert fixed == FIXED[0] and f"`{FIXED[2]}` scored the same there" in how, "a tie is named with the rule that broke it"

    rows = [{"task": "OpenCap", "setting": setting, "goal_source": "learned", "seed": seed, "episode": i,
             "initial_state": i, "success": success, "region": "y-4cm", "start_subtask": 0}
            for seed in range(3) for i in range(10) for setting, success in (("gaze", i < 8), (FIXED[2], i < 3))]
    (g3,) = [c for c in comparisons(rows, "OpenCap", "learned", ["y-4cm"], fixed=FIXED[2]) if c.hypothesis == "G3"]
    assert np.isclose(g3.interval.mean, 0.5) and g3.interval.seeds == 3
    assert not [c for c in comparisons(rows, "OpenCap", "learned", ["y-4cm"]) if c.hypothesis == "G3"]
