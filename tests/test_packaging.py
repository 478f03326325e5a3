"""The wheel carries what the installed tool reads at run time (a non-editable install has no
repository around it): the data card template, the JSON Schemas, the example build config, and
the compiled Huffman walk of the camera decoder; torch comes only with the ``torch`` extra."""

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
        wheel_metadata = next(
            archive.read(n).decode() for n in names if n.endswith(".dist-info/METADATA")
        )
    assert card == (ROOT / "data_card.md").read_bytes()  # the top-level template itself
    assert "labeling/build.example.toml" in names
    assert [n for n in names if n.startswith("collector/camera/_jpegscan") and n.endswith(".so")], (
        names
    )
    shipped = {n for n in names if n.startswith("schemas/json/")}
    assert shipped == {f"schemas/json/{p.name}" for p in (ROOT / "schemas" / "json").glob("*.json")}
    # torch only through the extra, pinned to the one CPU build
    requires = [line for line in wheel_metadata.splitlines() if line.startswith("Requires-Dist:")]
    assert [r for r in requires if "torch" in r] == [
        'Requires-Dist: torch==2.13.0; extra == "torch"'
    ]


def test_the_tool_never_imports_torch() -> None:
    """The base install has no torch: only labeling.torch_dataset imports it."""
    code = (
        "import sys, dronet_collect.cli, labeling.build.pipeline, labeling.reader, labeling.hub; "
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)
    importers = [
        p.relative_to(ROOT).as_posix()
        for package in (
            "dronet_collect",
            "schemas",
            "formats",
            "collector",
            "labeling",
            "firmware_stubs",
        )
        for p in (ROOT / package).rglob("*.py")
        if "import torch" in p.read_text() or "from torch" in p.read_text()
    ]
    assert importers == ["labeling/torch_dataset.py"]
