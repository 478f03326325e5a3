"""The wheel carries what the installed tool reads at run time (a non-editable install has no
repository around it): the data card template, the JSON Schemas, the example build config, and
the compiled Huffman walk of the camera decoder."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_wheel_ships_the_data_card_template_and_the_schemas(tmp_path: Path) -> None:
    # from a copy, as a fresh clone: no build/ left over from an earlier build
    source = tmp_path / "src"
    junk = shutil.ignore_patterns(
        ".*",
        "build",
        "dist",
        "*.egg-info",
        "node_modules",
        "cache",
        "demo-output",
        "test-artifacts",
        "*.so",  # an in-place build of the extension: the wheel must compile its own
    )
    shutil.copytree(ROOT, source, ignore=junk, symlinks=True)
    pip = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps"]
    subprocess.run([*pip, "-w", str(tmp_path), str(source)], check=True, timeout=300)
    (wheel,) = tmp_path.glob("dronet_collect-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        card = archive.read("labeling/data_card.md")
    assert card == (ROOT / "data_card.md").read_bytes()  # the top-level template itself
    assert "labeling/build.example.toml" in names
    assert [n for n in names if n.startswith("collector/_jpegscan") and n.endswith(".so")], names
    shipped = {n for n in names if n.startswith("schemas/json/")}
    assert shipped == {f"schemas/json/{p.name}" for p in (ROOT / "schemas" / "json").glob("*.json")}
