"""Stage: dataset build and review. Reads MCAP, labels, balances, augments, splits, exports
Parquet and the PULP-Dronet v3 layout, writes the data card; the viser browser.

May import: ``schemas``; never ``collector`` or ``firmware_stubs``. I/O: yes, in its adapter
modules (MCAP loader, Parquet writer, browser); the stage logic (labels, balance, augment, split)
is pure (checked by import-linter).
"""
