"""Adapter. ``dronet-collect`` sub-commands of the dataset stage (``build``, ``export``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from labeling.build.config import BuildConfig, ExportFormat, OutputConfig, parse_config
from labeling.errors import DatasetError

# The stage modules (pyarrow, cv2, matplotlib) are imported inside the commands, so that
# `dronet-collect --help` and the other commands start fast.

app = typer.Typer()


def load_config(path: Path | None, seed: int | None) -> BuildConfig:
    """The config file (or the defaults), with ``--seed`` applied over it."""
    config = BuildConfig()
    if path is not None:
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as err:
            raise DatasetError(
                f"config {str(path)!r} is not UTF-8 text (byte {err.start}); give a TOML file"
            ) from err
        except OSError as err:
            raise DatasetError(f"cannot read config {str(path)!r}: {err.strerror or err}") from err
        config = parse_config(text, source=str(path))
    if seed is not None:
        from dataclasses import replace

        config = replace(config, seed=seed)
    return config


@app.command()
def build(
    sessions: Annotated[
        Path, typer.Argument(help="Directory of recordings (<acquisition>.mcap), or one file.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Dataset directory to create.")],
    config: Annotated[
        Path | None,
        typer.Option(help="TOML build config (see labeling/build.example.toml)."),
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Override the config's seed.")] = None,
    workers: Annotated[int, typer.Option(min=1, help="Worker processes.")] = 2,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out.")] = False,
    card_template: Annotated[
        Path | None, typer.Option(help="Data card template (default: data_card.md).")
    ] = None,
    progress: Annotated[bool, typer.Option(help="Show progress bars.")] = True,
    pixels: Annotated[
        bool,
        typer.Option(
            "--pixels",
            help="Also store each row's decoded network input (config [output] pixels).",
        ),
    ] = False,
) -> None:
    """Label, balance, augment and split recorded acquisitions; write Parquet, manifest.json and
    a data card. The dataset appears atomically: on any error nothing is left at --out."""
    from dataclasses import replace

    from labeling.build.pipeline import build_dataset
    from labeling.summary import print_build_summary

    build_config = load_config(config, seed)
    if pixels:
        build_config = replace(build_config, output=OutputConfig(pixels=True))
    outcome = build_dataset(
        sessions,
        out,
        build_config,
        workers=workers,
        overwrite=overwrite,
        show_progress=progress,
        card_template=card_template,
        inputs=[config] if config is not None else [],
    )
    print_build_summary(outcome)


@app.command()
def export(
    dataset: Annotated[Path, typer.Argument(help="A dataset made by `dronet-collect build`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory to create.")],
    format: Annotated[
        ExportFormat, typer.Option("--format", help="Target layout.")
    ] = ExportFormat.PULP_DRONET,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out.")] = False,
) -> None:
    """Export a built dataset to another layout (PULP-Dronet v3 folders, loaded unchanged by its
    training code)."""
    from labeling.export.pulp_dronet import export_pulp_dronet

    result = export_pulp_dronet(dataset, out, overwrite=overwrite)
    if result.replaced is not None:
        typer.echo(result.replaced)
    typer.echo(
        f"wrote {result.n_images} images in {result.n_acquisitions} acquisition folders to "
        f"{out} (PULP-Dronet v3 layout); train with: python training.py --data_path {out} "
        f"--data_path_testing {out}"
    )
