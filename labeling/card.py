"""Adapter. A built dataset's manifest (inputs' sha256, config, seed, counts, ``content_sha256``
over the data files) and data card (``README.md`` from ``data_card.md``), with the histogram PNG."""

from __future__ import annotations

import hashlib
import json
import string
from collections import Counter
from collections.abc import Mapping
from datetime import UTC, datetime
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from formats.hashing import sha256_file
from labeling import hub
from labeling.build.config import SplitMethod
from labeling.build.labels import BIN_NAMES
from labeling.build.outcome import BuildOutcome
from labeling.build.split import SPLITS
from labeling.build.stats import Baselines, baselines, split_bin_counts
from labeling.dataset_schema import (
    DATA_CARD_FILE,
    DATA_DIR,
    HISTOGRAM_FILE,
    MANIFEST_FILE,
    PARTITION_KEY,
    SCHEMA_VERSION,
    STATES_DIR,
)
from labeling.errors import DatasetError
from labeling.histogram import plot_histogram
from labeling.manifest import FORMAT as MANIFEST_FORMAT

# the top-level data_card.md, shipped inside the package through the link labeling/data_card.md
DEFAULT_TEMPLATE = Path(__file__).with_name("data_card.md")
FRACTION_TOLERANCE = 0.03  # a split more than 3 points off its target is a known limitation


def tool_version() -> str:
    try:
        return importlib_metadata.version("dronet-collect")
    except importlib_metadata.PackageNotFoundError:  # pragma: no cover - running from a tree
        return "0+unknown"


def content_files(root: Path, known: Mapping[str, str] | None = None) -> dict[str, str]:
    """Relative path -> sha256 of every data file, sorted by path (``known``: hashes taken by
    the workers right after writing; a file they did not report is hashed here)."""
    known = known or {}
    files = sorted(
        p for d in (DATA_DIR, STATES_DIR) if (root / d).is_dir() for p in (root / d).rglob("*")
    )
    hashes: dict[str, str] = {}
    for path in files:
        if path.is_file():
            relative = path.relative_to(root).as_posix()
            hashes[relative] = known.get(relative) or sha256_file(path)
    return hashes


def content_hash(files: dict[str, str]) -> str:
    digest = hashlib.sha256()
    for rel, sha in sorted(files.items()):
        digest.update(f"{rel}\0{sha}\n".encode())
    return digest.hexdigest()


def _markdown(table: pd.DataFrame, index_name: str) -> str:
    header = [index_name, *map(str, table.columns)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for index, row in table.iterrows():
        lines.append("| " + " | ".join([str(index), *map(str, row.tolist())]) + " |")
    return "\n".join(lines)


def _split_method_text(outcome: BuildOutcome) -> str:
    split = outcome.config.split
    fractions = f"{split.train:.0%}/{split.valid:.0%}/{split.test:.0%}"
    if split.method is SplitMethod.ACQUISITION:
        return (
            f"by whole acquisition, stratified on the 6 label bins, target {fractions} of frames "
            "(no flight appears in two splits)"
        )
    return (
        f"temporal within each acquisition and label bin (the paper's rule), {fractions}, guard "
        f"gap {split.guard_s:g} s ({outcome.plan.n_guard_dropped} frames dropped)"
    )


def _split_table(
    rows: pd.DataFrame, acq_split: dict[str, list[str]]
) -> tuple[str, dict[str, float]]:
    originals = rows.loc[~rows["augmented"]]
    n_orig = max(len(originals), 1)
    table = []
    shares: dict[str, float] = {}
    for split in SPLITS:
        part = rows.loc[rows["split"] == split]
        n_o = int((~part["augmented"]).sum())
        shares[split] = n_o / n_orig
        n_acq = sum(1 for splits in acq_split.values() if split in splits)
        table.append([n_acq, n_o, int(part["augmented"].sum()), len(part), f"{shares[split]:.1%}"])
    frame = pd.DataFrame(
        table,
        index=list(SPLITS),
        columns=["acquisitions", "originals", "augmented", "rows", "share of originals"],
    )
    return _markdown(frame, "split"), shares


def _baseline_table(result: Baselines) -> str:
    lines = [
        "| predictor | metric | value |",
        "|---|---|---|",
        f"| always yaw-rate 0 (go straight) | RMSE | {result.rmse_always_zero_yaw:.4f} |",
        f"| always collision 0 | accuracy | {result.accuracy_always_no_collision:.4f} |",
        f"| always collision 1 | accuracy | {result.accuracy_always_collision:.4f} |",
        f"| (test frames) | count | {result.n_frames} |",
    ]
    return "\n".join(lines)


def _sync_note(outcome: BuildOutcome) -> str:
    """Which sync each recording had (docs/benchmarks.md: the accuracy of each)."""
    methods = Counter(a.sync for a in outcome.acquisitions)
    names = {"gpio_tick": "the GPIO tick", "host_clock": "the fitted host clock (no tick)"}
    parts = [f"{n} by {names.get(m, m)}" for m, n in sorted(methods.items())]
    return "Sync: " + ", ".join(parts) + "."


def _acquisition_table(outcome: BuildOutcome, acq_split: dict[str, list[str]]) -> str:
    lines = [
        (
            "| acquisition | split | frames kept | scenario | path | obstacles | behaviour | "
            "light | height (m) | place | date | source |"
        ),
        "|" + "---|" * 12,
    ]
    originals = {  # per written acquisition: its rows are that acquisition's rows of the dataset
        w.acquisition_id: int((~w.rows["augmented"].to_numpy(dtype=bool)).sum())
        for w in outcome.written
    }
    for acq in outcome.acquisitions:
        c = acq.characteristics
        kept = originals.get(acq.acquisition_id, 0)
        lines.append(
            f"| {acq.acquisition_id} | {','.join(acq_split.get(acq.acquisition_id, [])) or '-'} | "
            f"{kept} | {c.scenario} | {c.path} | {c.obstacles} | {c.behaviour} | {c.light} | "
            f"{c.height_m:g} | {c.place_id or '-'} | {c.date or '-'} | "
            f"{'emulator' if acq.emulated else 'drone'} |"
        )
    return "\n".join(lines)


def _limitations(outcome: BuildOutcome, shares: dict[str, float]) -> str:
    items = []
    n_emulated = sum(a.emulated for a in outcome.acquisitions)
    if n_emulated:
        items.append(
            f"{n_emulated} of {len(outcome.acquisitions)} acquisitions are **emulated** "
            "(firmware_stubs' rendered world, not real Himax images); do not report results "
            "trained or tested on them as real-world performance."
        )
    for split, target in zip(SPLITS, outcome.config.fractions, strict=True):
        if abs(shares[split] - target) > FRACTION_TOLERANCE:
            items.append(
                f"The {split} split holds {shares[split]:.1%} of the frames (target "
                f"{target:.0%}): with few acquisitions a whole-acquisition split cannot hit the "
                "fractions; record more acquisitions."
            )
    reports = [a.report for a in outcome.acquisitions]
    unmatched = sum(r.n_unmatched for r in reports)
    bad = sum(r.n_bad_status for r in reports)
    invalid = sum(r.n_invalid_range for r in reports)
    if unmatched or bad:
        items.append(
            f"{unmatched} unmatched and {bad} undecodable frames were dropped before labelling."
        )
    items.append(
        f"{invalid} labelled frames (before balancing) have an invalid range reading (status "
        f"not in {list(outcome.config.collision.valid_statuses)}); they are labelled "
        "collision 0 and flagged `range_valid = false`."
    )
    if outcome.config.split.method is SplitMethod.TEMPORAL:
        items.append(
            "The temporal split keeps frames of the same flight in train and test: it measures "
            "within-flight generalisation and leaks near-duplicate frames across splits."
        )
    items.append(
        "Collision is the ToF rule (one beam along the heading): obstacles beside the beam or "
        "below/above it are not labelled. Yaw-rate is the pilot's command, not the drone's rate."
    )
    return "\n".join(f"- {item}" for item in items)


def write_card_and_manifest(
    outcome: BuildOutcome, root: Path, *, card_template: Path | None = None
) -> dict[str, Any]:
    """Write manifest.json, the card (README.md) and the histogram into ``root``; return the
    manifest."""
    template_path = card_template or DEFAULT_TEMPLATE
    try:
        template = string.Template(template_path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        raise DatasetError(
            f"the data card template {str(template_path)!r} is not UTF-8 text (byte {err.start})"
        ) from err
    except OSError as err:
        raise DatasetError(
            f"cannot read the data card template {str(template_path)!r} ({err.strerror}); "
            "pass --card-template FILE"
        ) from err
    rows = outcome.rows
    acq_split: dict[str, list[str]] = {  # what a groupby over the rows gives, per acquisition
        w.acquisition_id: sorted(set(w.rows["split"].tolist()), key=SPLITS.index)
        for w in sorted(outcome.written, key=lambda w: w.acquisition_id)
        if len(w.rows)
    }
    originals = rows.loc[~rows["augmented"]]
    test = originals.loc[originals["split"] == "test"]
    test_baselines = baselines(
        test["yaw_rate"].to_numpy(dtype=np.float64), test["collision"].to_numpy(dtype=np.int8)
    )
    counts = split_bin_counts(rows)
    split_table, shares = _split_table(rows, acq_split)
    plot_histogram(rows, test_baselines, root / HISTOGRAM_FILE)
    balance = outcome.plan.balance
    files = content_files(root, outcome.files)
    config = outcome.config
    manifest: dict[str, Any] = {
        "format": MANIFEST_FORMAT,
        "schema_version": SCHEMA_VERSION,
        "tool_version": tool_version(),
        "built_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "seed": config.seed,
        "config": config.to_dict(),
        "inputs": [
            {
                "acquisition_id": a.acquisition_id,
                "path": str(a.path.resolve()),
                "sha256": a.sha256,
                "size_bytes": a.size_bytes,
                "emulated": a.emulated,
                "sync": a.sync,
                "characteristics": a.characteristics.to_metadata(),
                "frames_recorded": a.report.n_frames,
                "unmatched": a.report.n_unmatched,
                "bad_status": a.report.n_bad_status,
                "invalid_range": a.report.n_invalid_range,
                "deleted_by_overrides": a.report.n_deleted,
                "collision_overridden": a.report.n_forced,
                "splits": acq_split.get(a.acquisition_id, []),
            }
            for a in outcome.acquisitions
        ],
        "balance": {
            "target": balance.target,
            "frames_before": balance.n_before,
            "zero_yaw_before": balance.n_zero_before,
            "zero_yaw_removed": balance.n_removed,
            "zero_yaw_share_after": round(balance.zero_share_after, 6),
        },
        "split": {
            "method": str(config.split.method),
            "fractions_target": list(config.fractions),
            "fractions_achieved": {s: round(v, 6) for s, v in shares.items()},
            "guard_dropped": outcome.plan.n_guard_dropped,
        },
        "counts": {
            split: {str(k): int(v) for k, v in counts.loc[split].to_dict().items()}
            for split in SPLITS
        },
        "baselines_test": {
            "rmse_always_zero_yaw": test_baselines.rmse_always_zero_yaw,
            "accuracy_always_no_collision": test_baselines.accuracy_always_no_collision,
            "accuracy_always_collision": test_baselines.accuracy_always_collision,
        },
        "files": files,
        "content_sha256": content_hash(files),
    }
    (root / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1, allow_nan=True) + "\n")
    label_table = _markdown(counts[[*BIN_NAMES, "total"]], "split")
    n_emulated = sum(a.emulated for a in outcome.acquisitions)
    source_note = (
        f"Source: {n_emulated} emulated and {len(outcome.acquisitions) - n_emulated} real "
        "acquisitions (the `emulator` metadata record of each recording says which). "
        + _sync_note(outcome)
    )
    side = config.augment.crop_size_px
    storage_note = (
        "Images: `image` holds each frame's JPEG as received (augmented copies re-encoded at "
        f"quality {config.augment.jpeg_quality}). "
        + (
            f"This build also stores the network input decoded (`[output] pixels = true`): "
            f"`pixels` is {side}x{side} uint8, row-major, PULP-Dronet's CenterCrop of the "
            "originals and each augmented copy before its JPEG encoding; "
            "`labeling.reader.iter_training_batches` reads it without decoding."
            if config.output.pixels
            else "Built without the optional decoded `pixels` column (`build --pixels` adds "
            "it, so a trainer reads arrays without decoding JPEGs)."
        )
    )
    split_rows = {s: int((rows["split"] == s).sum()) for s in SPLITS}
    values = {
        "dataset_name": outcome.out.name,
        "dataset_name_yaml": json.dumps(outcome.out.name),  # a JSON string is a YAML scalar
        "size_category": hub.size_category(len(rows)),
        "hf_configs": hub.configs_yaml(DATA_DIR, PARTITION_KEY, split_rows),
        "hf_dataset_info": hub.dataset_info_yaml(
            sum((root / rel).stat().st_size for rel in files if rel.startswith(f"{DATA_DIR}/")),
        ),
        "storage_note": storage_note,
        "tool_version": tool_version(),
        "build_date": manifest["built_at"][:10],
        "n_acquisitions": len(outcome.acquisitions),
        "n_frames_total": len(originals),
        "collision_threshold_mm": config.collision.threshold_mm,
        "yaw_source": str(config.yaw.source),
        "yaw_full_scale_dps": f"{config.yaw.full_scale_dps:g}",
        "source_note": source_note,
        "split_method": _split_method_text(outcome),
        "seed": config.seed,
        "split_table": split_table,
        "label_table": label_table,
        "yaw_histogram_png": HISTOGRAM_FILE,
        "balance_removed": f"{balance.n_removed} (of {balance.n_zero_before})",
        "balance_target": (
            f"rule: {balance.target}; zero-yaw share {balance.zero_share_before:.1%} before, "
            f"{balance.zero_share_after:.1%} after"
        ),
        "baseline_table": _baseline_table(test_baselines),
        "acquisition_table": _acquisition_table(outcome, acq_split),
        "limitations": _limitations(outcome, shares),
    }
    try:
        card = template.substitute(values)
    except (KeyError, ValueError) as err:
        raise DatasetError(
            f"data card template {str(template_path)!r} has an unknown placeholder {err}; "
            f"known: {sorted(values)!r}"
        ) from err
    if card.startswith("<!--"):  # the template's note to editors is not part of the card
        card = card[card.index("-->") + 3 :].lstrip()
    (root / DATA_CARD_FILE).write_text(card)
    return manifest
