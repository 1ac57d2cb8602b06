"""Figures (the paper's Figs 5-7 and more), tables and statistics, from run series and summaries.

Works on plain data (series dicts, summaries, CSV rows): it imports nothing of the experiments, so
that they can write their own figures."""
