"""Goal-conditioned behaviour cloning on the wrapper's observations: the library behind
``train/bc.py`` and ``train/compare.py`` (the only part of gazegoal, with :mod:`gazegoal.features`,
that uses torch).

    config.py    TrainConfig: the flags of a run, their help, their validation
    runs.py      run and evaluation folders, named by what shapes them
    data.py      the dataset stages (collect, segment, render, split) and demos to tensors
    policy.py    the policy (an SB3 MLP over standardised inputs) and its training loop
    actor.py     predictions to actions (action chunks, temporal ensembling)
    rollouts.py  evaluation on independent workers, videos
    selection.py the kept checkpoint chosen by rollouts from the validation demos' placements
    run.py       run(config): the whole job
    cluster.py   runs and evaluation chunks as Ray tasks (the optional ray extra)

    from gazegoal.training import TrainConfig, run
    metrics = run(TrainConfig(goals="gaze", eval_episodes=10))
"""

from .config import TrainConfig, parse_config
from .run import run

__all__ = ["TrainConfig", "parse_config", "run"]
