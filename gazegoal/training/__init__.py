"""Goal-conditioned behaviour cloning on the wrapper's observations: the library behind
``train/bc.py`` and ``train/compare.py`` (the only part of gazegoal, with
:mod:`gazegoal.segmentation.features`, that uses torch).

    config.py    TrainConfig: the flags of a run, their help, their validation
    runs.py      run and evaluation folders, named by what shapes them
    data.py      the dataset stages (collect, segment, render, split) and demos to tensors
    policy.py    the policy (an SB3 MLP over standardised inputs) and its training loop
    actor.py     predictions to actions (action chunks, temporal ensembling)
    rollouts.py  evaluation on independent workers, videos, Rerun recordings
    selection.py the kept checkpoint chosen by rollouts from the validation demos' placements
    job.py       run(config): the whole job; run_all(configs): many, as Ray tasks
    cluster.py   runs and evaluation chunks as Ray tasks (the optional ray extra)
    success.py   a success rate's Wilson interval (metrics.json's, the study's tables')

    from gazegoal.training import TrainConfig, run
    (metrics,) = run(TrainConfig(goals="gaze", eval_episodes=10))  # one per --eval-placements region
"""

from gazegoal.lazy import lazy_exports as _lazy_exports

# imported when first used: a flag, a config or a report needs config.py alone, not torch
_EXPORTS = {"TrainConfig": "config", "parse_config": "config", "run": "job"}

__all__ = ["TrainConfig", "parse_config", "run"]

__getattr__, __dir__ = _lazy_exports(__name__, _EXPORTS)
