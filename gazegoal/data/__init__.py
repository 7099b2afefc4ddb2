"""The data stage: what every later stage reads and writes.

    dataset.py   the HDF5 format (robomimic's layout plus gaze), its errors, demo loading, boundaries
    files.py     atomic writes (JSON, CSV, any file), setting a file aside, room for a write
    machine.py   the numerics a process is pinned to and what a computation's bits depend on

The simulation (:mod:`gazegoal.envs`) writes datasets with these modules and imports no other part
of the core but :mod:`gazegoal.constants`. Nothing is imported here: ``import gazegoal`` pins the
numerics (``machine.py``) before numpy loads, and this package comes first.
"""
