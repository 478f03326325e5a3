"""The bad-input campaign: every generated case of ``tests/faults/campaign.py``, run in-process.

Case by case: exit 2 with ONE stderr line (``dronet-collect: error: ...``) naming the file or
option, or exit 0/3 with the damage (or what ``--overwrite`` replaced) in the output; never a
traceback; nothing written outside the command's output; every input byte-identical after.
``BAD_INPUT_WRITE=1`` rewrites the table in docs/reliability.md from the run.
"""

from __future__ import annotations

import os
import shutil
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dronet_collect.cli import app
from labeling.build.config import BuildConfig
from labeling.build.pipeline import build_dataset
from tests.faults.campaign import (
    REJECT,
    REJECT_OR_REPORT,
    REPORT,
    Assets,
    Case,
    all_cases,
    iter_outside,
    snapshot,
)
from tests.fixtures.mcap_factory import write_acquisition, write_session

runner = CliRunner()
CASES = all_cases()
RESULTS: dict[str, str] = {}  # case id -> "exit 2" | "reported" (for the table)
REPORT_FILE = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"
BEGIN, END = "<!-- bad-input:begin -->", "<!-- bad-input:end -->"


@pytest.fixture(scope="module")
def assets(tmp_path_factory: pytest.TempPathFactory) -> Assets:
    root = tmp_path_factory.mktemp("assets")
    recording = write_acquisition(root / "rec", "acq0", n_frames=20, seed=4).path
    sessions = root / "S"
    write_session(sessions, 2, n_frames=20)
    dataset = root / "D"
    build_dataset(sessions, dataset, BuildConfig(), workers=1, show_progress=False)
    export, resynced, recovered = root / "E", root / "r.mcap", root / "v.mcap"
    plot = root / "p.png"
    for argv in (
        ["export", str(dataset), "--out", str(export)],
        ["resync", str(recording), "-o", str(resynced)],
        ["recover", str(recording), "-o", str(recovered)],
        ["inspect", str(recording), "--plot", str(plot)],
    ):
        result = runner.invoke(app, argv)
        assert result.exit_code == 0, (argv, result.output)
    return Assets(recording, sessions, dataset, export, resynced, recovered, plot)


def test_the_campaign_is_large_and_covers_every_command() -> None:
    assert len(CASES) >= 200, len(CASES)
    commands = {case.command for case in CASES}
    assert commands >= {"inspect", "resync", "recover", "build", "export", "browse", "emulate",
                        "record", "demo", "collect", "map-controls"}  # fmt: skip


def _check(case: Case, folder: Path, assets: Assets) -> str:
    if case.setup is not None:
        case.setup(folder, assets)
    before = snapshot(folder)
    result = runner.invoke(app, case.argv(folder))
    after = snapshot(folder)
    output = result.output
    assert "Traceback" not in output, output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(
        result.exception
    )
    outside = list(iter_outside(before, after, case.output))
    assert not outside, f"written or changed outside the output: {outside}"
    rejected = result.exit_code == 2
    if case.outcome == REJECT or (case.outcome == REJECT_OR_REPORT and rejected):
        assert rejected, (result.exit_code, output)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dronet-collect: error: "), result.stderr
        assert case.names in lines[0], (case.names, lines[0])
        assert case.output == "-" or not os.path.lexists(folder / case.output), "partial output"
        return "exit 2"
    assert case.outcome in (REPORT, REJECT_OR_REPORT)
    assert result.exit_code in (0, 3), (result.exit_code, output)
    assert case.report in output, (case.report, output)
    return "reported"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, assets: Assets, tmp_path: Path) -> None:
    RESULTS[case.id] = _check(case, tmp_path, assets)
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_write_the_table() -> None:
    """Refresh docs/reliability.md's table (``BAD_INPUT_WRITE=1``, after a full campaign)."""
    if os.environ.get("BAD_INPUT_WRITE") != "1":
        pytest.skip("BAD_INPUT_WRITE=1 rewrites docs/reliability.md")
    assert len(RESULTS) == len(CASES), "run the whole campaign to write its table"
    by_command: dict[str, Counter[str]] = {}
    for case in CASES:
        by_command.setdefault(case.command, Counter())[RESULTS[case.id]] += 1
    rows = [
        f"Last run: {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {len(CASES)} cases.",
        "",
        "| subcommand | cases | exit 2, one line | exit 0/3, reported | failed |",
        "|---|---|---|---|---|",
    ]
    for command, counts in sorted(by_command.items()):
        total = sum(counts.values())
        rows.append(
            f"| `{command}` | {total} | {counts['exit 2']} | {counts['reported']} | "
            f"{total - counts['exit 2'] - counts['reported']} |"
        )
    rows.append(f"| all | {len(CASES)} | {sum(c['exit 2'] for c in by_command.values())} | "
                f"{sum(c['reported'] for c in by_command.values())} | 0 |")  # fmt: skip
    text = REPORT_FILE.read_text()
    start, stop = text.index(BEGIN) + len(BEGIN), text.index(END)
    REPORT_FILE.write_text(text[:start] + "\n" + "\n".join(rows) + "\n" + text[stop:])
