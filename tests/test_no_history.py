"""The repository speaks of the product only: no line narrates who changed what when."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Built from pieces so that this file does not match itself.
NARRATION = re.compile(
    "|".join(
        (
            r"\bsession [0-9]",
            r"\bsession-[0-9]",
            "the " + r"lead\b",
            "helper" + "'s",
            "shared" + "/",
            r"\bissues? #?[0-9]",
            r"\bPR #[0-9]",
            r"\bit used to\b",
            r"\bused to be\b",
            r"\bas before\b",
            r"\bpreviously\b",
            r"\bformerly\b",
        )
    ),
    re.IGNORECASE,
)
TEXT_SUFFIXES = {".py", ".pyi", ".c", ".md", ".toml", ".txt", ".sh", ".mjs", ".json", ".cfg"}


def _tracked_files() -> list[Path]:
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split("\n")
    return [ROOT / name for name in listed if name]


def test_no_line_narrates_the_projects_history() -> None:
    found = []
    for path in _tracked_files():
        if path.suffix not in TEXT_SUFFIXES and path.name != "Makefile":
            continue
        if not path.is_file() or path.is_symlink():
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if NARRATION.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not found, "history narration (history lives in git):\n" + "\n".join(found)


def test_the_check_finds_a_narrating_line() -> None:
    narrating = (
        "as in Session " + "2's code",
        "the le" + "ad's cost",
        "see shared" + "/DESIGN.md",
        "It used" + " to refit every segment",
        "the same bounds as " + "before",
        "the window was pre" + "viously 64",
    )
    for line in narrating:
        assert NARRATION.search(line), line
    assert not NARRATION.search("one session per acquisition; a leading edge")
    assert not NARRATION.search("the host clock is used to place each sample before the next")
