"""The study stage: what the runs of :mod:`gazegoal.training` show, read from the files they wrote.

    study.py           the downstream study: its settings, hypotheses and margins, per-episode
                       files, pairing, each setting's summary
    intervals.py       the t-interval over training seeds, the verdict rule, Holm's correction and
                       the simulation that calibrates them
    generalization.py  the generalisation study: the expert rule that admits a placement region,
                       success by region, G1 and G2 per outside region
    plots.py           the figures: success bars, paired differences, the dose-response, success
                       against distance

Nothing is imported here: ``train/report.py`` reads the study without torch or the simulator.
"""
