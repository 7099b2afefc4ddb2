"""The goals stage: a demo's sub-task boundaries become the sub-goals a policy is conditioned on.

    schemes.py       the goal schemes (gaze, oracle, fixed, final, none), GoalSpace, Episode and
                     GoalSpec, what an env is given as goals
    episodes.py      a dataset's demos as goal-source episodes, with their goal images
    wrappers.py      SubgoalWrapper and its goal sources (demo goals, learned goals, demo starts)
    registration.py  make_env, the entry point of the ``GazeGoal-<Task>`` ids

Nothing is imported here: a flag or a config reads ``schemes.py`` without the simulator.
"""
