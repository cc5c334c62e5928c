"""Sweeps: the comparison's grid (scenarios x controllers x observations x LMPs x estimator models x training
seeds) as cells, each a task on Ray, stored by the hash of its configuration.

- :mod:`train.sweeps.spec`: :class:`SweepSpec`, the TOML spec, every key checked before anything runs;
- :mod:`train.sweeps.cells`: :class:`Cell`, the grid expanded into cells, and :func:`run_cell`, one cell's
  work (importable and runnable without Ray);
- :mod:`train.sweeps.store`: :class:`Store`, one folder per cell, written atomically, ``result.json`` last;
- :mod:`train.sweeps.runner`: the cells run sequentially or as Ray tasks, with progress and Ctrl-C;
- :mod:`train.sweeps.summary`: per cell group the mean over training seeds and its 95% interval.

The command is :mod:`train.sweep`; importing any of these starts nothing (Ray is imported when a sweep runs).
"""
