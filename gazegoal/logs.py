"""How the commands talk: results on stdout, diagnostics through :mod:`logging` on stderr.

Quiet by default: warnings and errors of gazegoal's own loggers, robosuite's errors only.
``--verbose`` adds gazegoal's progress notes (a discarded demo attempt, a skipped file) and
robosuite's warnings; ``--debug`` also lets an error's traceback through.
"""

from __future__ import annotations

import logging

from gazegoal.envs import show_robosuite_warnings


def configure(verbose: bool = False) -> None:
    """Route gazegoal's messages to stderr, at INFO when ``verbose``, else WARNING."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(name)s: %(message)s" if verbose else "%(message)s", force=True)
    if verbose:
        show_robosuite_warnings("WARNING")
