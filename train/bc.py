"""Goal-conditioned behaviour cloning on gaze sub-goals (or fixed-horizon, oracle, final, no goals).

    python train/bc.py --goals gaze                      # the whole job on a fresh checkout
    python train/bc.py --goals fixed --horizon 10 --seed 1
    python train/bc.py --eval-placements train,y-2cm     # one training, evaluated in two placement regions
    python train/bc.py --help                            # every flag, with its default

Stages, each skipped when its output exists and matches its parameters:
1. collect the task's demos (gazegoal collect, states only);
2. segment them from gaze (gazegoal segment, position only: CLIP weights need the model hub);
3. split demos into train/valid (robomimic's ``mask/train`` and ``mask/valid``) and relabel every
   step with its goal under the chosen scheme;
4. train an SB3 ``MultiInputPolicy`` over the wrapper's Dict observation (inputs standardised
   with the training demos' statistics) by maximum likelihood of the expert's actions; with
   ``--chunk K`` it predicts the next K actions (ACT's action chunks), and the rollout averages
   the K predictions made for each step (ACT's temporal ensembling); ``--ema`` keeps a moving
   average of the weights and ``--lr-schedule cosine`` decays the learning rate; the epoch kept
   is the one whose rollouts from the validation demos' placements succeed most (``--select
   rollouts``) or the one with the best validation loss (``--select nll``);
5. evaluate by rollouts through ``gym.make("GazeGoal-<Task>")`` on initial states the policy never
   saw (for ``--goal-source demo``, with or without goals, the test set's demos, or the
   validation demos after ``--select nll``; fresh seeds for the learned sources), in each placement
   region of ``--eval-placements`` (outside the training region: fresh placements drawn there, or
   that region's own test set); optionally save GIFs of the first ``--videos`` episodes and Rerun
   recordings of the first ``--rerun`` (sub-goal, its switches, progress, outcome).

A run folder ``OUT/<task>-<goals>-s<seed>-<hash>/`` is one trained policy (``policy.zip``,
``train_log.json``), its hash over the flags that shape training and a fingerprint of the demos.
Each evaluation of it (goal source, slack, episodes, step limit) gets a folder inside,
``eval-<source>-<hash>/`` (``eval-<source>-<region>-<hash>/`` outside the training region) with
``metrics.json``, the GIFs and the recordings, so evaluating a policy another way does not train
it again.
``--ray`` evaluates in chunks on Ray (the same episodes; docs/cluster.md). The stages are library
code: :mod:`gazegoal.training`.
"""

from __future__ import annotations

import sys

from gazegoal import logs
from gazegoal.training import TrainConfig, parse_config


def main(argv: list[str] | None = None) -> int:
    config = parse_config(TrainConfig, argv, description=__doc__)
    logs.configure(config.verbose)
    from gazegoal.envs.recorder import check_local_workers  # the simulator and torch: not for --help
    from gazegoal.training import run

    try:
        if not config.ray:
            check_local_workers(config.workers)
        run(config)
    except (ValueError, FloatingPointError, FileNotFoundError) as exc:  # DatasetError is a ValueError
        if config.debug:
            raise
        print(f"bc.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # finished stages are on disk; a run resumes from them
        print("\nbc.py: interrupted; finished stages are kept (run the same command to resume)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
