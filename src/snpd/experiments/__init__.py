"""Sec. 5 of the paper and beyond: scenarios and their configuration, building a run from a scenario
(once, :mod:`snpd.experiments.build`), metrics, run records, batches, sweeps, and the experiments
``reproduce``, ``compare`` and ``disturbance``."""
