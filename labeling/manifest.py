"""Adapter. A built dataset's ``manifest.json``, read and checked: format, schema version,
shape, and the data files it lists (present, same sha256)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Final

from formats.hashing import sha256_file
from labeling.dataset_schema import MANIFEST_FILE, SCHEMA_VERSION
from labeling.errors import DatasetError

FORMAT: Final = "dronet-collect dataset"
READABLE_SCHEMA_VERSIONS: Final = frozenset({1, SCHEMA_VERSION})


def is_dataset(path: Path) -> bool:
    """Is ``path`` a directory holding a manifest written by ``build`` (the only thing
    ``build --overwrite`` replaces)?"""
    try:
        doc = json.loads((path / MANIFEST_FILE).read_bytes())
    except (OSError, ValueError):
        return False
    return path.is_dir() and isinstance(doc, dict) and doc.get("format") == FORMAT


def _shape_problem(doc: object) -> str | None:
    if not isinstance(doc, dict):
        return f"holds a JSON {type(doc).__name__}, not an object"
    if doc.get("format") != FORMAT:
        return f"has format {doc.get('format')!r}, not {FORMAT!r}"
    version = doc.get("schema_version")
    if isinstance(version, bool) or version not in READABLE_SCHEMA_VERSIONS:
        return (
            f"has schema_version {version!r}; this version reads "
            f"{sorted(READABLE_SCHEMA_VERSIONS)!r} (rebuild the dataset, or upgrade dronet-collect)"
        )
    inputs = doc.get("inputs")
    if not isinstance(inputs, list) or not all(
        isinstance(e, dict)
        and isinstance(e.get("acquisition_id"), str)
        and isinstance(e.get("splits", []), list)
        and all(isinstance(s, str) for s in e.get("splits", []))
        for e in inputs
    ):
        return "has no list of inputs with an acquisition_id and splits each"
    files = doc.get("files")
    if not isinstance(files, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in files.items()
    ):
        return "has no files table (relative path -> sha256)"
    if not isinstance(doc.get("config", {}), dict):
        return "has a config that is not an object"
    return None


def read_manifest(dataset: Path) -> dict[str, Any]:
    """The manifest of ``dataset``; DatasetError naming the file when it is missing, not JSON,
    of another shape or of an unknown schema version."""
    path = dataset / MANIFEST_FILE
    if not dataset.is_dir():
        raise DatasetError(
            f"{str(dataset)!r} is not a directory; pass a dataset made by `dronet-collect build`"
        )
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise DatasetError(
            f"{str(dataset)!r} is not a dataset made by `dronet-collect build` (no "
            f"{MANIFEST_FILE}); build one first"
        ) from None
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"cannot read {str(path)!r}: {err}; rebuild the dataset") from err
    try:
        doc = json.loads(text)
    except ValueError as err:
        raise DatasetError(f"{str(path)!r} is not JSON ({err}); rebuild the dataset") from err
    problem = _shape_problem(doc)
    if problem is not None:
        raise DatasetError(f"manifest {str(path)!r} {problem}")
    manifest: dict[str, Any] = doc
    return manifest


def check_files(dataset: Path, manifest: dict[str, Any]) -> None:
    """Every data file the manifest lists is there with its sha256; DatasetError with the
    counts (missing, damaged) and the first of each otherwise."""
    missing: list[str] = []
    damaged: list[str] = []
    for relative, sha in sorted(manifest["files"].items()):
        path = dataset / relative
        try:
            if sha256_file(path) != sha:
                damaged.append(relative)
        except FileNotFoundError:
            missing.append(relative)
        except OSError:
            damaged.append(relative)
    if missing or damaged:
        parts = [
            f"{len(found)} {what} (first {found[0]!r})"
            for what, found in (("missing", missing), ("damaged or changed", damaged))
            if found
        ]
        raise DatasetError(
            f"dataset {str(dataset)!r}: of the {len(manifest['files'])} data files its "
            f"{MANIFEST_FILE} lists, {' and '.join(parts)}; rebuild the dataset"
        )
