"""Adapter. The dataset build: a map over acquisitions (worker processes), the dataset-wide
plan, the card, all into one atomic output folder."""

from __future__ import annotations

import contextlib
import multiprocessing
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TypeVar

import pandas as pd
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from formats.atomic import atomic_directory
from formats.outputs import check_output
from labeling.build.config import BuildConfig
from labeling.build.outcome import BuildOutcome
from labeling.build.plan import plan_dataset
from labeling.build.writer import label_acquisition, write_acquisition
from labeling.card import write_card_and_manifest
from labeling.errors import DatasetError
from labeling.manifest import is_dataset
from labeling.recordings.load import find_recordings

_R = TypeVar("_R")


def _map(
    func: Callable[..., _R],
    tasks: Sequence[tuple[Any, ...]],
    *,
    pool: ProcessPoolExecutor | None,
    progress: Progress | None,
    description: str,
    weights: Sequence[int] | None = None,
) -> list[_R]:
    """``[func(*t) for t in tasks]`` over worker processes, results in task order."""
    weights = list(weights) if weights is not None else [1] * len(tasks)
    task_id = progress.add_task(description, total=sum(weights)) if progress else None
    results: list[_R | None] = [None] * len(tasks)
    if pool is None or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            results[i] = func(*task)
            if progress is not None and task_id is not None:
                progress.advance(task_id, weights[i])
    else:
        futures: dict[Future[_R], int] = {pool.submit(func, *t): i for i, t in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                i = futures[future]
                results[i] = future.result()
                if progress is not None and task_id is not None:
                    progress.advance(task_id, weights[i])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return [r for r in results if r is not None]


def _ready() -> bool:
    return True


@contextlib.contextmanager
def _worker_pool(workers: int, n_tasks: int) -> Iterator[ProcessPoolExecutor | None]:
    """Worker processes forked from this one (POSIX): they start in a millisecond with every
    module already imported, where a forkserver or spawn start imports pandas, pyarrow and cv2
    (and the CLI's ``__main__``) again, ~1 s of CPU per build. They are forked at once, before
    the progress bar's thread starts. A fork copies only the calling thread, and a lock another
    thread holds at that moment (a stream's, the logging module's) stays held in the child: so
    when other threads run (a caller's), the workers come from a forkserver preloaded with this
    module instead."""
    if workers <= 1 or n_tasks <= 1:
        yield None
        return
    methods = multiprocessing.get_all_start_methods()
    context: multiprocessing.context.BaseContext
    if "fork" in methods and threading.active_count() == 1:
        context = multiprocessing.get_context("fork")
    elif "forkserver" in methods:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["labeling.build.writer"])
    else:
        context = multiprocessing.get_context()
    with ProcessPoolExecutor(max_workers=min(workers, n_tasks), mp_context=context) as pool:
        pool.submit(_ready).result()  # a fork context starts every worker on this submit
        yield pool


def make_progress(enabled: bool) -> Progress:
    """Bars on stderr, only on a terminal (a pipe or a log gets the summary alone)."""
    console = Console(stderr=True)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not (enabled and console.is_terminal),
        transient=False,
    )


def build_dataset(
    sessions: Path,
    out: Path,
    config: BuildConfig,
    *,
    workers: int = 2,
    overwrite: bool = False,
    show_progress: bool = True,
    card_template: Path | None = None,
    inputs: Sequence[Path] = (),
) -> BuildOutcome:
    """Build ``out`` from the recordings in ``sessions``; nothing is left at ``out`` on failure.

    ``out`` may not overlap ``sessions``, ``card_template`` or ``inputs`` (the config file);
    ``overwrite`` replaces only an earlier dataset."""
    sources = [sessions, *([card_template] if card_template else []), *inputs]
    if sessions.is_file():
        sources.append(sessions.with_name(f"{sessions.name.removesuffix('.mcap')}.overrides.json"))
    target = check_output(
        out,
        sources,
        option="--out",
        overwrite=overwrite,
        kind="a dataset made by `dronet-collect build`",
        ours=is_dataset,
    )
    paths = find_recordings(sessions)
    with (
        atomic_directory(out, overwrite=target.replaces is not None) as tmp,
        _worker_pool(workers, len(paths)) as pool,
        make_progress(show_progress) as progress,
    ):
        labelled = _map(
            label_acquisition,
            [(p, config, tmp) for p in paths],
            pool=pool,
            progress=progress,
            description="label",
        )
        all_frames = pd.concat([a.frames for a in labelled], ignore_index=True)
        if all_frames.empty:
            raise DatasetError(
                f"no labelled frames in {str(sessions)!r} (every frame unmatched or undecodable);"
                " check the recordings with `dronet-collect inspect`"
            )
        planned, plan = plan_dataset(all_frames, config)
        groups = dict(iter(planned.groupby("acquisition_id", sort=True)))
        tasks = [
            (a, groups.get(a.acquisition_id, planned.iloc[0:0]), tmp, config) for a in labelled
        ]
        try:
            written = _map(
                write_acquisition,
                tasks,
                pool=pool,
                progress=progress,
                description="write",
                weights=[len(t[1]) + 1 for t in tasks],
            )
        except OSError as err:
            raise DatasetError(f"cannot write the dataset into {str(out)!r}: {err}") from err
        outcome = BuildOutcome(
            out, tuple(labelled), tuple(written), plan, config, replaced=target.replaced_line()
        )
        write_card_and_manifest(outcome, tmp, card_template=card_template)
    return outcome
