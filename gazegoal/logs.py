"""How the commands talk: results on stdout, diagnostics through :mod:`logging` on stderr.

Quiet by default: warnings and errors of gazegoal's own loggers, robosuite's errors only.
``--verbose`` adds gazegoal's progress notes (a discarded demo attempt, a skipped file) and
robosuite's warnings; ``--debug`` also lets an error's traceback through.
"""

from __future__ import annotations

import logging
import sys

from gazegoal.envs import show_robosuite_warnings

_handler = logging.StreamHandler(sys.stderr)  # one, however often a command configures it


def configure(verbose: bool = False) -> None:
    """Send gazegoal's messages to stderr, from INFO when ``verbose``, else from WARNING; the root
    logger (an application's, pytest's) still receives them."""
    _handler.setFormatter(logging.Formatter("%(name)s: %(message)s" if verbose else "%(message)s"))
    logger = logging.getLogger("gazegoal")
    logger.setLevel(logging.INFO if verbose else logging.WARNING)
    if _handler not in logger.handlers:
        logger.addHandler(_handler)
    if verbose:
        show_robosuite_warnings("WARNING")
