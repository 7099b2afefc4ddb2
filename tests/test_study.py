"""The study's analysis (gazegoal.study.study, gazegoal.study.intervals, train/report.py): pairing, the interval
over training seeds and its calibration, verdicts, Holm's correction, H1's comparator."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gazegoal.study.intervals import ALPHA, Design, holm, seed_interval, simulate, t_bounds, verdict
from gazegoal.study.study import HEADLINE, best_fixed, fixed_seeds, load_episode_rows, paired, tied_with_best, write_run

ROOT = Path(__file__).resolve().parents[1]


def simulated_run(results, setting, seed, rate, rng, episodes=20, source="demo", task="OpenCap"):
    rows = [{"task": task, "setting": setting, "goal_source": source, "seed": seed, "episode": i,
             "initial_state": 1_000_000 + i, "success": bool(rng.random() < rate), "subtasks_done": 1, "steps": 100}
            for i in range(episodes)]
    write_run(results, rows, {"task": task, "setting": setting, "goal_source": source, "seed": seed,
                              "run": f"run-{setting}-{seed}", "kept_epoch": 99, "select_success": rate,
                              "select_progress": 1.0})


def test_the_seed_interval_covers_the_true_difference_at_its_level_on_the_studys_design():
    """Simulated studies of the study's shape (5 seeds x 50 paired episodes, seeds spreading 0.15):
    a 95 % interval covers the true difference 93-97 % of the time (Monte Carlo error 0.5 %), where
    resampling 5 seeds (the first interval) or pooling the episodes would be too narrow."""
    design = Design(seeds=5, effect=0.1, sigma=0.15, base=0.7)
    counts = simulate(design, 2000, np.random.default_rng(0))
    means = (counts[..., 0] - counts[..., 1]) / design.episodes
    _, low, high = t_bounds(means, confidence=0.95)
    covered = np.mean((low <= design.effect) & (design.effect <= high))
    assert 0.93 <= covered <= 0.97, covered
    only_a, only_b, n = counts[..., 0].sum(-1), counts[..., 1].sum(-1), design.seeds * design.episodes
    mean = (only_a - only_b) / n  # the episodes pooled, as if independent
    half = 1.96 * np.sqrt(((only_a + only_b) / n - mean**2) / n)
    assert np.mean(np.abs(mean - design.effect) <= half) < covered - 0.1, \
        "an interval that ignores the seeds' spread is too narrow"


def test_the_rule_does_not_support_a_difference_at_its_margin_more_often_than_it_may():
    """At the calibration's worst design (H3's margin -0.10 near the ceiling, seeds spreading 0.30)
    the rule's interval calls the null "supported" at most 2.5 % of the time (+ 3 Monte Carlo
    errors), where a 95 % t-interval does so 3.4 % of the time; and one known null study (every seed
    with the same successes in both settings) is not supported at margin 0."""
    design = Design(seeds=5, effect=-0.10, sigma=0.30, base=0.99)
    counts = simulate(design, 20_000, np.random.default_rng(1))
    means = (counts[..., 0] - counts[..., 1]) / design.episodes
    assert np.mean(t_bounds(means)[1] > design.effect) <= 0.025 + 3 * 0.0011
    assert np.mean(t_bounds(means, confidence=0.95)[1] > design.effect) > 0.03, "why the level is 97 %, not 95 %"
    null = {seed: np.r_[np.ones(seed + 3), -np.ones(seed + 3), np.zeros(40)] for seed in range(5)}
    iv = seed_interval(null)
    assert iv.mean == 0 and verdict(iv.low, iv.high, 0.0) == "undetermined" and iv.p_above(0.0) >= ALPHA
    assert seed_interval({0: np.ones(50)}).low == -1, "one seed says nothing about the spread between seeds"


def test_holm_adjusts_a_familys_p_values_step_down():
    assert holm([0.01, 0.04, 0.03]) == [0.03, 0.06, 0.06]
    assert holm([0.012, 0.2, 0.001]) == [0.024, 0.2, 0.003], "the smallest times 3, the next times 2, monotone"
    assert holm([]) == []


def test_verdicts_follow_the_interval_and_the_margin():
    assert verdict(0.01, 0.2, 0.0) == "supported"
    assert verdict(-0.3, -0.01, 0.0) == "refuted"
    assert verdict(-0.05, 0.05, 0.0) == "undetermined"
    assert verdict(-0.09, 0.02, -0.10) == "supported", "H3's margin is -0.10, not 0"


def test_h1s_fixed_horizon_is_chosen_by_selection_once_all_three_have_run():
    def run(setting, seed, score, progress=1.0, source="demo"):
        return {"task": "OpenCap", "setting": setting, "goal_source": source, "seed": seed, "select_success": score,
                "select_progress": progress}

    runs = [run("fixed H=5", 0, 0.9), run("fixed H=10", 0, 0.6), run("fixed H=10", 1, 0.8)]
    assert best_fixed(runs, "OpenCap") is None, "H1 is against the best of H = 5, 10, 20, not of those run so far"
    runs += [run("fixed H=20", 0, 0.95), run("fixed H=20", 1, 0.5)]
    assert best_fixed(runs, "OpenCap") == "fixed H=5", "the highest mean selection success over seeds"
    assert best_fixed(runs, "WrapCandy") is None
    tied = [run("fixed H=5", 0, 0.8, 1.8), run("fixed H=10", 0, 0.8, 1.9), run("fixed H=20", 0, 0.8, 1.9)]
    assert best_fixed(tied, "OpenCap") == "fixed H=10", "ties: more sub-tasks done, then the shorter horizon"
    assert tied_with_best(tied, "OpenCap") == ["fixed H=20"]
    # MoveFlask's selection scores: equal means over 3 seeds whose float sums differ in the last bit
    exact = [run("fixed H=5", s, v, v + 1) for s, v in enumerate((1.0, 0.9, 0.7))] + \
        [run("fixed H=20", s, v, v + 1) for s, v in enumerate((0.8, 0.8, 1.0))] + [run("fixed H=10", 0, 0.5)]
    assert np.mean([0.8, 0.8, 1.0]) > np.mean([1.0, 0.9, 0.7]), "float rounding would choose H = 20"
    assert best_fixed(exact, "OpenCap") == "fixed H=5" and tied_with_best(exact, "OpenCap") == ["fixed H=20"], \
        "an exact tie goes to the shorter horizon, and the other is named"
    once = [run("fixed H=5", 0, 0.9), run("fixed H=5", 0, 0.9, source="learned"), run("fixed H=5", 1, 0.1),
            run("fixed H=10", 0, 0.6), run("fixed H=20", 0, 0.55), run("fixed H=20", 1, 0.55)]
    assert best_fixed(once, "OpenCap") == "fixed H=10", "a seed's learned-goal row is the same policy: counted once"
    assert fixed_seeds(once, "OpenCap") == 1 and fixed_seeds(once, "WrapCandy") == 0


def test_settings_are_paired_by_seed_and_initial_state_and_a_mismatch_is_refused(tmp_path):
    rng = np.random.default_rng(1)
    for seed in range(3):
        simulated_run(tmp_path, "gaze", seed, 1.0, rng)
        simulated_run(tmp_path, "none", seed, 0.0, rng)
    simulated_run(tmp_path, "oracle", 0, 0.5, rng)
    rows = load_episode_rows(tmp_path)
    diffs = paired(rows, "OpenCap", "demo", "gaze", "none")
    assert sorted(diffs) == [0, 1, 2] and all((d == 1).all() for d in diffs.values())
    iv = seed_interval(diffs)
    assert (iv.mean, iv.low, iv.high, iv.seed_sd) == (1.0, 1.0, 1.0, 0.0)
    assert sorted(paired(rows, "OpenCap", "demo", "gaze", "oracle")) == [0], "only the seeds both have"

    other = tmp_path / "OpenCap" / "oracle-demo-s0.csv"
    other.write_text(other.read_text().replace("1000003", "2000003"))
    with pytest.raises(ValueError, match="seed 0: 'gaze' and 'oracle' were not evaluated on the same episodes"):
        paired(load_episode_rows(tmp_path), "OpenCap", "demo", "gaze", "oracle")


def test_report_regenerates_the_page_from_the_files(tmp_path):
    rng = np.random.default_rng(2)
    for seed in range(5):
        for setting, rate in (("gaze", 0.9), ("none", 0.1), ("fixed H=5", 0.4), ("fixed H=10", 0.5),
                              ("fixed H=20", 0.3), ("oracle", 1.0), ("oracle +5", 0.2), ("oracle +20", 1.0),
                              ("oracle -2", 1.0)):
            if seed < 3 or setting in ("gaze", "none"):  # H2 at its 5 seeds, the rest at 3
                simulated_run(tmp_path, setting, seed, rate, rng)
    simulated_run(tmp_path, "oracle -5", 0, 1.0, rng)  # D below its replication: shown, not counted
    for seed in (3, 4):  # one fixed horizon at 5 seeds: H1 pairs 5, but its choice waits for the others'
        simulated_run(tmp_path, "fixed H=10", seed, 0.5, rng)
    for seed in range(3):  # an exploratory goal source (hypotheses.md's E2): the same policies, other goals
        for setting, rate in (("gaze", 0.9), ("fixed H=10", 0.5)):
            simulated_run(tmp_path, setting, seed, rate, rng, source="learned-windows")
    readme = tmp_path / "project.md"
    readme.write_text(f"# A project\n\n{HEADLINE[0]}\nan old table\n{HEADLINE[1]}\n\nThe rest.\n")
    report = [sys.executable, str(ROOT / "train" / "report.py"), "--results", str(tmp_path), "--headline", str(readme)]
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    project = readme.read_text()
    assert "an old table" not in project and project.startswith("# A project") and project.endswith("The rest.\n")
    (row,) = [line for line in project.splitlines() if line.startswith("| OpenCap | demo |")]
    h2 = seed_interval(paired(load_episode_rows(tmp_path), "OpenCap", "demo", "gaze", "none"))
    assert row.split(" | ")[3] == f"{h2.mean:+.2f} ({h2.low:+.2f} to {h2.high:+.2f}) **supported**", \
        "the headline's short table: gaze - none with its interval and the verdict after Holm"
    assert "| H1: gaze - best fixed | H2: gaze - none | H3: gaze - oracle |" in project
    page = (tmp_path / "README.md").read_text()
    assert "| gaze | " in page and "| fixed H=10 | " in page
    h1 = next(line for line in page.splitlines() if line.startswith("| H1 |"))
    assert "fixed H=10 | 5 |" in h1 and "| supported (interim: the fixed horizons at 3 of 5 seeds) |" in h1, \
        "the best fixed horizon by selection, not by test success; interim until every horizon has its seeds"
    h3 = next(line for line in page.splitlines() if line.startswith("| H3 |"))
    assert h3.endswith("(interim: 3 of 5 seeds) |"), "a verdict before the replication is interim"
    h2 = next(line for line in page.splitlines() if line.startswith("| H2 |"))
    assert "| 5 |" in h2 and h2.endswith("| supported | supported |"), "the verdict, then after Holm's correction"
    assert "| p above / below margin | Holm-adjusted | verdict | after Holm |" in page
    assert "| H5 | final | 0 |" in page and "not run" in page
    dose = {line.split(" | ")[0][2:]: line for line in page.splitlines() if line.startswith(("| +", "| -"))}
    assert sorted(dose) == ["+20", "+5", "-2", "-5"] and dose["+5"].endswith("| no |") and dose["+20"].endswith("| yes |")
    assert dose["-5"].endswith("| -1.00 to +1.00 | no (interim: 1 of 3 seeds) |"), "one seed: no spread, no tolerance"
    assert ("earlier: 2 steps (1 shift complete; interim, not counted: -5), "
            "later: 20 steps (2 shifts complete; not monotone: +5 not tolerated).") in page, \
        "the rule's largest tolerated shift at full replication, and a smaller one it does not tolerate"
    assert (tmp_path / "opencap-demo-dose.png").stat().st_size
    assert "| OpenCap | demo | 5/5 | 0/3 | 3/5 | 3/5 | 5/5 | 3/5 | 0/3 | 5/5 | 3/10 |" in page, \
        "the grid: seeds run / planned (5 for H1-H3's settings on OpenCap, 3 for the rest), D's perturbations complete"
    assert "| MoveFlask | learned | 0/3 |" in page and "\n34 of the " in page, "5 * 3 + 3 * 3 + 3 * 3 runs evaluated, and D's -5 at one seed"
    assert (tmp_path / "differences.png").stat().st_size and (tmp_path / "opencap-demo.png").stat().st_size
    exploratory = page.split("## OpenCap, learned-windows goals (exploratory: E2)\n")[1].split("\n## ")[0]
    assert "a description, not a test" in exploratory and "| gaze | " in exploratory
    (e2,) = [line for line in exploratory.splitlines() if line.startswith("| H")]
    assert e2.startswith("| H1 | fixed H=10 | 3 |") and e2.endswith("| (E2: none) |"), "what has run, no verdict"
    assert "learned-windows" not in project, "an exploratory question stays out of the headline"

    readme.write_text("# A project without the headline's lines\n")
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 2 and f"--headline {readme}: expected one line" in result.stderr
    assert readme.read_text() == "# A project without the headline's lines\n"

    (tmp_path / "OpenCap" / "broken.csv").write_text("task,setting\nOpenCap,gaze\n")
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 2 and "broken.csv: expected the columns" in result.stderr
    assert "Traceback" not in result.stderr


def test_runs_trained_again_on_another_machine_are_shown_beside_their_first_evaluation(tmp_path):
    results, again = tmp_path / "results", tmp_path / "reproduction"
    rng = np.random.default_rng(3)
    for seed in range(2):
        simulated_run(results, "oracle", seed, 0.5, rng)
    first = [r for r in load_episode_rows(results) if r["seed"] == 1]
    rerun = [r | {"success": not r["success"] if r["episode"] < 3 else r["success"], "steps": 101} for r in first]
    write_run(again, rerun, {"task": "OpenCap", "setting": "oracle", "goal_source": "demo", "seed": 1,
                             "run": "run-oracle-1", "kept_epoch": 59, "trained_on": "AMD EPYC (AVX512)"})
    report = [sys.executable, str(ROOT / "train" / "report.py"), "--results", str(results), "--headline", "",
              "--reruns", str(again)]
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    page = (again / "README.md").read_text()
    wins = [sum(r["success"] for r in load_episode_rows(results) if r["seed"] == s) for s in (0, 1)]
    assert (f"| OpenCap | oracle | demo | 1 | not recorded; AMD EPYC (AVX512) | 99 -> 59 | {wins[1]}/20, "
            f"{sum(r['success'] for r in rerun)}/20 | 3 | 20 | {wins[0]}/{wins[1]} |") in page
    assert "Over these 1 runs:" in page and "3 of the 20 episodes changed outcome, 20 took another number" in page
    assert "| oracle |" in (results / "README.md").read_text(), "the study's page keeps the first evaluation"

    write_run(again, rerun[:-1], {"task": "OpenCap", "setting": "oracle", "goal_source": "demo", "seed": 1,
                                  "run": "run-oracle-1"})
    result = subprocess.run(report, capture_output=True, text=True, check=False)
    assert result.returncode == 2 and "OpenCap 'oracle' demo seed 1: the second evaluation's episodes" in result.stderr


def test_a_side_studys_page_leaves_the_studys_headline_and_reruns_alone(tmp_path):
    side, again = tmp_path / "results-recollected", tmp_path / "reproduction"
    simulated_run(side, "oracle", 0, 0.5, np.random.default_rng(4))
    again.mkdir()
    findings = tmp_path / "findings.md"
    findings.write_text(f"# Findings\n\n{HEADLINE[0]}\nthe study's table\n{HEADLINE[1]}\n")
    report = [sys.executable, str(ROOT / "train" / "report.py"), "--results", str(side)]
    result = subprocess.run(report, capture_output=True, text=True, check=False, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    page = (side / "README.md").read_text()
    assert page.startswith("# The downstream study's results (side study: results-recollected") and "| oracle | " in page
    assert "## The grid" not in page, "the grid is the study's plan, not a side study's"
    assert "the study's table" in findings.read_text(), "findings.md's headline is the study's (docs/results) alone"
    assert not (again / "README.md").exists(), "a side study's reruns live in reproduction-recollected/"


def test_a_side_study_known_to_the_study_gets_the_grid_of_its_plan_and_may_join_the_headline(tmp_path):
    rng = np.random.default_rng(5)
    docs = tmp_path / "docs"
    study, e1, recollected = (docs / name for name in ("results", "results-100demos", "results-wrapcandy-recollected"))
    for seed in range(2):
        for task in ("OpenCap", "WrapCandy"):
            simulated_run(study, "gaze", seed, 0.9, rng, task=task)
            simulated_run(study, "none", seed, 0.2, rng, task=task)
        simulated_run(e1, "gaze", seed, 0.9, rng)
        simulated_run(recollected, "gaze", seed, 0.5, rng, task=task)
        simulated_run(recollected, "none", seed, 0.5, rng, task=task)
    simulated_run(e1, "oracle", 0, 0.9, rng)  # a setting E1 does not plan: shown, not counted
    findings = docs / "findings.md"  # the headline's page beside the study's folder
    findings.write_text(f"# Findings\n\n{HEADLINE[0]}\nan old table\n{HEADLINE[1]}\n")
    report = [sys.executable, str(ROOT / "train" / "report.py"), "--results"]
    for folder in (e1, recollected, study):
        result = subprocess.run([*report, str(folder)], capture_output=True, text=True, check=False, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-2000:]

    e1_page = (e1 / "README.md").read_text()
    oracle_wins = sum(r["success"] for r in load_episode_rows(e1) if r["setting"] == "oracle")
    assert f"| oracle | {oracle_wins}/20 |" in e1_page, "a setting the side study does not plan is still on its page"
    assert "| OpenCap | demo | 2/5 | - | 1/- | - | 0/5 | - | - | 0/5 | - |" in e1_page, \
        "E1 plans gaze, fixed H=10 and none at 5 seeds and no D; its oracle run is shown outside the plan"
    assert "| MoveFlask |" not in e1_page and "\n2 of the 30 planned runs" in e1_page
    assert "| H2 | none | 0 |" in e1_page, "E1 plans gaze and none"
    assert "| H1 |" not in e1_page and "| H3 |" not in e1_page and "| H4 |" not in e1_page, \
        "a hypothesis outside the side study's plan is not listed (H1 needs every fixed horizon, E1 plans one), " \
        "though its oracle run is there to pair"
    assert "| WrapCandy | learned | 0/5 | 0/3 | 0/5 |" in (recollected / "README.md").read_text()
    assert "[results-wrapcandy-recollected](../results-wrapcandy-recollected/README.md)" in \
        (study / "README.md").read_text(), "the study's page links the side studies beside it"

    project = findings.read_text()
    rows = [line for line in project.splitlines() if line.startswith("| OpenCap") or line.startswith("| WrapCandy")]
    assert [line.split(" | ")[0] for line in rows] == ["| OpenCap", "| WrapCandy", "| WrapCandy ‡"], \
        "the side study's comparison after the study's own of its task, marked"
    for row, folder in ((rows[1], study), (rows[2], recollected)):
        h2 = seed_interval(paired(load_episode_rows(folder), "WrapCandy", "demo", "gaze", "none"))
        assert row.split(" | ")[3].startswith(f"{h2.mean:+.2f} ({h2.low:+.2f} to {h2.high:+.2f})"), \
            "each row quotes its own study's files"
    assert "‡ WrapCandy's whole study" in project and "(results-wrapcandy-recollected/README.md)" in project
    assert "100demos" not in project, "E1's rows stay on its own page"

    (recollected / "WrapCandy" / "gaze-demo-s0.csv").write_text(
        "task,setting,goal_source,seed,episode,initial_state,success,subtasks_done,steps\nWrapCandy,gaze,demo,0,0\n")
    result = subprocess.run([*report, str(study)], capture_output=True, text=True, check=False, cwd=tmp_path)
    assert result.returncode == 2 and "gaze-demo-s0.csv: episode row '0': expected whole numbers" in result.stderr
    assert "Traceback" not in result.stderr and findings.read_text() == project, "a bad side file changes nothing"


def test_a_side_studys_plan_names_the_studys_tasks_and_settings():
    from gazegoal.study.study import SIDE_STUDIES, SideStudy

    assert all(study.tasks and study.settings for study in SIDE_STUDIES.values())
    with pytest.raises(ValueError, match=r"SideStudy 'E9': expected settings from gaze, .*got \['fixedH10'\]"):
        SideStudy("E9", ("OpenCap",), ("gaze", "fixedH10"))  # a flag's spelling, not the setting's name


def test_a_results_chart_takes_each_seeds_rate_and_refuses_the_tables_string(tmp_path):
    from gazegoal.study.plots import result_bars

    row = {"setting": "gaze", "success": 3, "episodes": 4, "low": 0.3, "high": 0.95, "subtasks_done": 1.5}
    result_bars([{**row, "per_seed": [0.5, 1.0]}], tmp_path / "bars.png")
    assert (tmp_path / "bars.png").stat().st_size
    with pytest.raises(TypeError, match="expected per_seed as a list of success rates, got '1/2'"):
        result_bars([{**row, "per_seed": "1/2"}])


def test_dose_response_segmentations_are_the_true_boundaries_moved_in_the_training_and_test_sets(
        dataset, test_set, tmp_path):
    import h5py

    from gazegoal.goals.schemes import boundaries_from_subtask
    from gazegoal.training.config import TrainConfig
    from gazegoal.training.data import ensure_segmentation, ensure_test_dataset, write_perturbed_oracle

    data, test = tmp_path / "opencap.hdf5", tmp_path / "opencap-test.hdf5"
    data.write_bytes(dataset[0].read_bytes())
    test.write_bytes(test_set.read_bytes())
    params = write_perturbed_oracle(data, shift=5)
    assert ensure_segmentation(data) == params, "bc.py trains on the perturbed boundaries it finds"
    ensure_test_dataset(TrainConfig(dataset=str(data), test_dataset=str(test), goal_source="demo"), params)
    for path in (data, test):
        with h5py.File(path) as f:
            for name, group in f["data"].items():
                truth = boundaries_from_subtask(group["subtask"][()])
                assert len(truth) > 2, "a demo with a boundary to move"
                stored = group["subtask_boundaries"]
                assert stored.attrs["status"] == "ok"
                assert stored[()].tolist() == [0, *(truth[1:-1] + 5).tolist(), truth[-1]], (path.name, name)


def test_the_dose_responses_zero_shift_is_the_oracle(dataset, tmp_path):
    """D's k = 0 is the "oracle" setting's runs: unperturbed, the dose-response's path (gaze goals on
    stored boundaries) gives every demo, frame for frame, the boundaries the oracle scheme derives from
    the sub-task labels, and so the same sub-goals."""
    from gazegoal.envs.opencap import OpenCap
    from gazegoal.goals.episodes import load_episodes
    from gazegoal.goals.schemes import GoalSpace
    from gazegoal.training.data import write_perturbed_oracle

    data = tmp_path / "opencap.hdf5"
    data.write_bytes(dataset[0].read_bytes())
    write_perturbed_oracle(data, shift=0)
    space = GoalSpace.from_tolerances(OpenCap.goal_tolerances)
    (oracle, _), (unmoved, skipped) = load_episodes(data, space, "oracle"), load_episodes(data, space, "gaze")
    assert skipped == 0 and [e.name for e in unmoved] == [e.name for e in oracle]
    for ours, theirs in zip(unmoved, oracle):
        np.testing.assert_array_equal(ours.boundaries, theirs.boundaries)
        np.testing.assert_array_equal(ours.goals, theirs.goals)
