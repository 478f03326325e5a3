"""The bad-input corpus through every command that reads a recording or writes an output.

Bad input must end in exit 2, ONE line on stderr (``dronet-collect: error: ...``), no traceback
and nothing left at the output (no partial file, no temp file). A foreign but valid file may be
accepted by a command that reads "any MCAP" (``inspect``, ``recover``), never by ``build``.
The commands run in-process (typer's runner: a traceback would surface as ``result.exception``);
``test_the_real_process_prints_one_line`` checks the same through the console script.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from collector.sync.quality import implausible_epochs
from dronet_collect.cli import app
from tests.collector.conftest import (
    DRONET,
    start_emulator,
    start_recorder,
)
from tests.faults.corpus import write_corpus
from tests.fixtures.mcap_factory import write_acquisition

runner = CliRunner()

REJECT, ACCEPT = "reject", "accept"
COMMANDS = ("inspect", "recover", "resync", "build")
# What each command must do with each case; every case is rejected by build.
BROKEN = ("zero_length", "garbage", "wrong_magic", "magic_only")
EXPECT: dict[str, dict[str, str]] = {
    **{case: dict.fromkeys(COMMANDS, REJECT) for case in BROKEN},
    # a truncated file is what recover is for; the others must refuse it
    "truncated": {"inspect": REJECT, "recover": ACCEPT, "resync": REJECT, "build": REJECT},
    # valid MCAP of another tool: inspect and recover read any MCAP; ours need our topics
    "other_tool": {"inspect": ACCEPT, "recover": ACCEPT, "resync": REJECT, "build": REJECT},
    # renamed schemas over intact JSON: not our recording (resync checks the schemas too)
    "wrong_schemas": {"inspect": ACCEPT, "recover": ACCEPT, "resync": REJECT, "build": REJECT},
    # ticks going back every other message (log blocks / camera frames): a drone's tick goes
    # back only on a reboot, so resync refuses them; build reads the (intact) /sync/match
    "nonmonotonic_ticks": {"inspect": ACCEPT, "recover": ACCEPT, "resync": REJECT, "build": ACCEPT},
    "nonmonotonic_frames": {
        "inspect": ACCEPT,
        "recover": ACCEPT,
        "resync": REJECT,
        "build": ACCEPT,
    },
    # one STM32 reboot (log ticks restart near 0 once): a real drone's recording, resynced
    "rebooted": dict.fromkeys(COMMANDS, ACCEPT),
    # NaN tokens in the log blocks' JSON (not JSON; the recorder writes null): resync refuses
    # them; build reads the intact /sync/match
    "nan_values": {"inspect": ACCEPT, "recover": ACCEPT, "resync": REJECT, "build": ACCEPT},
    # NaN in /sync/match: no frame can be labelled, build refuses
    "nan_match": {"inspect": ACCEPT, "recover": ACCEPT, "resync": ACCEPT, "build": REJECT},
    # a 65000 x 65000 JPEG: resync skips its image motion, build refuses the recording
    "huge_jpeg": {"inspect": ACCEPT, "recover": ACCEPT, "resync": ACCEPT, "build": REJECT},
}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_corpus(tmp_path_factory.mktemp("corpus"))


def _args(command: str, path: Path, out: Path) -> list[str]:
    if command == "inspect":
        return ["inspect", str(path)]
    if command == "build":
        return ["build", str(path.parent), "-o", str(out / "dataset"), "--no-progress"]
    return [command, str(path), "-o", str(out / "out.mcap")]


# what the one error line of resync must say (besides the file's name)
RESYNC_PROBLEM = {
    "wrong_schemas": "has schema 'dronet.LogBlock.",
    "nonmonotonic_ticks": "the STM32 log ticks went back",
    "nonmonotonic_frames": "the camera frame ticks went back",
    "nan_values": "NaN is not JSON",
}


def assert_one_line_exit_2(result: Result) -> None:
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), result.exception
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dronet-collect: error: "), result.stderr
    assert "Traceback" not in result.output


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", sorted(EXPECT))
def test_bad_input_is_one_line_exit_2_and_nothing_partial(
    corpus: dict[str, Path], case: str, command: str, tmp_path: Path
) -> None:
    path = corpus[case]
    before = sorted(path.parent.iterdir())
    out = tmp_path / "out"
    out.mkdir()
    result = runner.invoke(app, _args(command, path, out))
    if EXPECT[case][command] == REJECT:
        assert_one_line_exit_2(result)
        assert not list(out.iterdir()), list(out.iterdir())  # nothing partial, no temp file
        if command == "resync" and case in RESYNC_PROBLEM:
            assert repr(str(path)) in result.stderr, result.stderr
            assert RESYNC_PROBLEM[case] in result.stderr, result.stderr
    else:
        assert result.exit_code in (0, 3), (result.exit_code, result.output, result.exception)
        assert result.exception is None or isinstance(result.exception, SystemExit)
    assert sorted(path.parent.iterdir()) == before  # the input folder is left alone


@pytest.mark.parametrize("name", ["../../x", "..", "a/b", ".hidden", "/abs"])
def test_path_like_acquisition_names_are_refused(name: str, tmp_path: Path) -> None:
    result = runner.invoke(app, ["record", "--out", str(tmp_path / "s"), "--name", name])
    assert_one_line_exit_2(result)
    assert not (tmp_path / "s").exists() and not (tmp_path.parent / "x.mcap").exists()


def test_export_of_something_that_is_not_a_dataset(tmp_path: Path) -> None:
    empty, garbage = tmp_path / "empty", tmp_path / "garbage"
    empty.mkdir()
    garbage.mkdir()
    (garbage / "manifest.json").write_text("{not json")
    (garbage / "frames.parquet").write_bytes(b"PAR1garbage")
    for dataset in (empty, garbage, tmp_path / "missing"):
        out = tmp_path / f"export-{dataset.name}"
        assert_one_line_exit_2(runner.invoke(app, ["export", str(dataset), "-o", str(out)]))
        assert not out.exists()


@pytest.mark.slow
def test_the_real_process_prints_one_line(corpus: dict[str, Path], tmp_path: Path) -> None:
    for case, command in (("garbage", "inspect"), ("truncated", "build"), ("other_tool", "resync")):
        proc = subprocess.run(
            [DRONET, *_args(command, corpus[case], tmp_path)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert proc.returncode == 2, (case, command, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert "Traceback" not in proc.stderr


# ------------------------------------------------------------- unwritable output, full disk
WRITERS = ("recover", "resync", "build")


@contextlib.contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    """A size-limited (or read-only) tmpfs at ``where``; skipped without root or mount(8)."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root and mount(8) (CI runs as root)")
    where.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.fixture
def good_recording(tmp_path: Path) -> Path:
    return write_acquisition(tmp_path / "sessions", "acq0", n_frames=40, seed=2).path


@pytest.mark.parametrize("command", WRITERS)
def test_an_output_below_a_file_is_refused(
    command: str, good_recording: Path, tmp_path: Path
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    assert_one_line_exit_2(runner.invoke(app, _args(command, good_recording, blocker)))
    assert blocker.read_text() == "not a directory"


@pytest.mark.parametrize("command", WRITERS)
def test_a_read_only_output_directory_is_refused(
    command: str, good_recording: Path, tmp_path: Path
) -> None:
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as out:
        assert_one_line_exit_2(runner.invoke(app, _args(command, good_recording, out)))
        assert not list(out.iterdir())


@pytest.mark.parametrize("command", WRITERS)
def test_a_full_disk_is_one_line_and_leaves_nothing(
    command: str, good_recording: Path, tmp_path: Path
) -> None:
    assert good_recording.stat().st_size > 64 * 1024  # it cannot fit
    with _tmpfs(tmp_path / "full", "size=64k") as out:
        assert_one_line_exit_2(runner.invoke(app, _args(command, good_recording, out)))
        assert not list(out.iterdir()), list(out.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("options", ["ro,size=1m", "size=64k"], ids=["read-only", "full"])
def test_record_to_a_read_only_or_full_disk_is_one_error_line(options: str, tmp_path: Path) -> None:
    """The full disk keeps the ``.mcap.part`` written so far (salvageable with ``recover``,
    as the error line says); no ``.mcap`` appears."""
    with _tmpfs(tmp_path / "disk", options) as out:
        emulator = start_emulator(tmp_path, "--time-scale", "2", "--seed", "1")
        recorder = start_recorder(emulator, out, "--name", "r", "--duration", "30")
        try:
            _out, err = recorder.communicate(timeout=120)
            assert emulator.stop() == 0, emulator.log_tail()
        finally:
            for proc in (recorder, emulator.proc):
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(30)
        assert recorder.returncode == 2, err
        assert "Traceback" not in err
        errors = [line for line in err.splitlines() if line.startswith("dronet-collect: error: ")]
        assert len(errors) == 1 and err.strip().splitlines()[-1] == errors[0], err
        assert not (out / "r.mcap").exists()
        assert {p.name for p in out.iterdir()} <= {"r.mcap.part"}


def test_a_reboot_every_few_seconds_is_plausible_and_ticks_going_back_on_their_own_are_not() -> (
    None
):
    assert implausible_epochs(2, 1, 5_000_000_000) is None  # one STM32 reboot in 5 s
    assert implausible_epochs(1, 2, 5_000_000_000) is None  # one GAP8 reset
    assert implausible_epochs(6, 6, 20_000_000_000) is None  # 2 + 20 s / 5 s
    assert implausible_epochs(7, 1, 20_000_000_000) == (
        "the STM32 log ticks went back 6 times in 20.0 s (7 epochs; a tick goes back only when "
        "the drone reboots, so at most 6 are plausible)"
    )
    problem = implausible_epochs(1, 3, 1_000_000_000)
    assert problem is not None and problem.startswith("the camera frame ticks went back 2 times")
