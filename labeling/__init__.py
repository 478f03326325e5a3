"""Stage: dataset build and review (label, balance, augment, split, Parquet, PULP-Dronet export,
data card, the browser). Imports ``formats`` and ``schemas`` only; stage logic is pure."""
