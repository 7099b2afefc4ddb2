"""A success rate's interval: each evaluation's ``success_ci95`` (``metrics.json``), the study's
tables and the scripted expert's success in each placement region read it from here. Training is
the first stage that measures a success rate; the study, a later stage, imports it.
"""

from __future__ import annotations


def wilson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (scipy's ``binomtest``); (0, 1) for no trials.

        >>> [round(v, 4) for v in wilson(1, 10)]
        [0.0179, 0.4042]
    """
    from scipy.stats import binomtest  # here: scipy.stats takes a second to import

    if n == 0:
        return 0.0, 1.0
    interval = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)
