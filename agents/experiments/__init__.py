"""Experiments: library functions that run agents on tasks, return data and write files.

``evaluate`` (one agent on one task), ``bench`` (Table II), ``reproduce`` (the paper end
to end), ``leaderboard`` (every registered agent on every benchmark task) with its
``statistics`` and ``report`` (tables and figures; no torch), ``robustness`` (agents
off the nominal arm) and ``tuning`` (an Optuna search over RL hyperparameters). The
``softarm`` command (:mod:`agents.cli`) only parses arguments, calls these and prints.
"""
