"""Adapter. The terminal summary printed after a build (rich table)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from labeling.build.split import SPLITS
from labeling.dataset_schema import DATA_CARD_FILE

if TYPE_CHECKING:
    from labeling.build.outcome import BuildOutcome


def print_build_summary(outcome: BuildOutcome, console: Console | None = None) -> None:
    console = console or Console()
    if outcome.replaced is not None:
        console.print(outcome.replaced, highlight=False, markup=False)
    rows = outcome.rows
    table = Table(title=f"dataset {outcome.out}")
    for column in ("split", "acquisitions", "originals", "augmented", "collision", "yaw = 0"):
        table.add_column(column, justify="right" if column != "split" else "left")
    for split in SPLITS:
        part = rows.loc[rows["split"] == split]
        originals = part.loc[~part["augmented"]]
        n = max(len(originals), 1)
        table.add_row(
            split,
            str(part["acquisition_id"].nunique()),
            str(len(originals)),
            str(int(part["augmented"].sum())),
            f"{(originals['collision'] == 1).sum() / n:.1%}",
            f"{(originals['yaw_rate'] == 0).sum() / n:.1%}",
        )
    console.print(table)
    balance = outcome.plan.balance
    console.print(
        f"balance: removed {balance.n_removed} of {balance.n_zero_before} zero-yaw frames "
        f"({balance.target}); seed {outcome.config.seed}; split by {outcome.config.split.method}"
    )
    console.print(f"data card: {outcome.out / DATA_CARD_FILE}")
    for acquisition in outcome.acquisitions:  # last: edits that changed nothing
        unused = acquisition.report.unused_edits
        if unused:
            console.print(
                f"warning: {len(unused)} edits of {acquisition.acquisition_id}.overrides.json "
                f"match no frame of the recording (frame_seq {', '.join(map(str, unused[:5]))}"
                f"{', ...' if len(unused) > 5 else ''}); they changed nothing",
                highlight=False,
                markup=False,
            )
