"""The scripted expert in each placement region (issue 41; ``train/expert_regions.py``): is each
region one the expert masters?

For each task, region and scene seed, one expert episode as a collection runs it (the hands' plan
and the operator's eyes from the seed, DART noise as bc.py collects its data), one row of
:data:`FIELDS` each, appended to a CSV as it ends so that an interrupted measurement resumes. Its
table gives per task and region the expert's success with its 95 % Wilson interval and whether the
generalisation study may use the region (:func:`gazegoal.study.generalization.expert_verdict`).
"""

from __future__ import annotations

import csv
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from gazegoal.envs.placements import TRAIN, regions
from gazegoal.envs.tasks import task_class
from gazegoal.training.success import wilson

from .generalization import FULL, MARGIN, expert_counts, expert_verdict

FIELDS = ("task", "region", "distance", "unit", "seed", "action_noise", "success", "steps")


def expert_jobs(tasks: list[str], names: str, seeds) -> list[tuple]:
    """(task, region, seed) of every episode asked for (``names``: comma-separated regions, or all
    of each task's): each seed in every region before the next seed, so a partial file covers the
    regions alike."""
    out = []
    for task in tasks:
        known = regions(task_class(task))
        asked = list(known) if names == "all" else names.split(",")
        for name in asked:
            if name not in known:
                raise ValueError(f"--regions: expected names of {task}'s regions ({', '.join(known)}), got {name!r}")
        out += [(task, name, seed) for seed in seeds for name in asked]
    return out


_ENVS: dict = {}  # per process: (task, region) -> environment, reused across episodes


def expert_episode(job: tuple, action_noise: float) -> dict:
    """One expert episode, as a row of :data:`FIELDS`; a MuJoCo error is a failed episode, its
    environment made afresh."""
    # here: the table and the page read this module without the simulator
    from gazegoal.envs.oracle import operator_profile
    from gazegoal.envs.recorder import run_episode
    from gazegoal.envs.tasks import make_task

    task, name, seed = job
    if (task, name) not in _ENVS:
        _ENVS[(task, name)] = make_task(task, placements=name)
    env = _ENVS[(task, name)]
    try:
        attempt = run_episode(env, seed, operator_profile(env.operator), images=False, action_noise=action_noise)
        success = attempt.success
    except Exception:  # noqa: BLE001  (as a collection counts it: a failed attempt)
        _ENVS.pop((task, name)).close()
        success = False
    r = env.region
    return {"task": task, "region": name, "distance": r.distance, "unit": r.unit, "seed": seed,
            "action_noise": action_noise, "success": int(success), "steps": env.timestep}


def read_expert(path: Path) -> list[dict]:
    """The expert's episode rows in ``path`` (none when it does not exist)."""
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def measure_expert(path: Path, jobs: list[tuple], action_noise: float, workers: int = 1) -> None:
    """Run each of ``jobs`` not yet in ``path`` with ``action_noise``, on ``workers`` processes,
    appending its row as it ends (on disk then: an interrupted run keeps it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    done = {(r["task"], r["region"], int(r["seed"]), float(r["action_noise"])) for r in read_expert(path)}
    todo = [job for job in jobs if (*job, action_noise) not in done]
    print(f"{len(todo)} episodes to run ({len(done)} in {path} already)")
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) if workers > 1 else None
        try:
            noise = [action_noise] * len(todo)
            for row in (pool.map(expert_episode, todo, noise) if pool else map(expert_episode, todo, noise)):
                writer.writerow(row)
                f.flush()  # on disk as it ends: an interrupted run keeps it
        finally:
            if pool:
                pool.shutdown(cancel_futures=True)


def expert_table(rows: list[dict]) -> str:
    """Per task and region: the expert's success, its Wilson interval, and whether the study may use
    the region: yes or no once FULL seeds have run in it and in the training region (no as soon as
    it has failed more than MARGIN seeds beyond what the training region can)."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        group = (row["task"], row["region"], row["distance"], row["unit"], row["action_noise"])
        groups.setdefault(group, []).append(row)
    lines = [f"| task | region | distance | DART noise | expert success | 95 % Wilson interval "
             f"| usable (at most {MARGIN} of {FULL} seeds more failed than in train) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (task, name, distance, unit, noise), members in groups.items():
        k, n = sum(int(r["success"]) for r in members), len(members)
        low, high = wilson(k, n)
        train = expert_counts([r for r in rows if r["action_noise"] == noise], task).get(TRAIN)
        verdict = "reference" if name == TRAIN else expert_verdict(k, n, *train) if train else "open (no train rows)"
        lines.append(f"| {task} | {name} | {f'{float(distance):g} {unit}'.strip()} | {noise} | {k}/{n} ({k / n:.0%}) | "
                     f"{low:.2f} to {high:.2f} | {verdict} |")
    return "\n".join(lines)


def write_expert_page(path: Path) -> str:
    """The table of the episodes in ``path``, written as README.md beside it; returns the table."""
    report = expert_table(read_expert(path))
    (path.parent / "README.md").write_text(
        "# The scripted expert in each placement region\n\n"
        f"Written by `python train/expert_regions.py` from [{path.name}]({path.name}), one row per "
        "episode; do not edit by hand. The regions and their distances: `envs/placements.py`, docs/tasks.md.\n\n"
        + report + "\n")
    return report
