"""The bad-input campaign's cases: generated, each breaking one thing for one subcommand.

A case writes its inputs into its own folder (copies of one small recording, session and
dataset made once), names the command line, the path the command may write (its output) and
what must happen: ``REJECT`` (exit 2, one line naming ``names``) or ``REPORT`` (exit 0 or 3,
``report`` in the output: the damage said, or what an ``--overwrite`` replaced).
"""

from __future__ import annotations

import json
import os
import shutil
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

REJECT, REPORT = "reject", "report"
REJECT_OR_REPORT = "reject or report"  # recover of a file cut inside its first records

Setup = Callable[[Path, "Assets"], None]


@dataclass(frozen=True, slots=True)
class Assets:
    """Made once per run: a recording, a folder of two, a dataset built from it, an export."""

    recording: Path
    sessions: Path
    dataset: Path
    export: Path
    resynced: Path  # a file `resync` wrote
    recovered: Path  # a file `recover` wrote
    plot: Path  # a PNG `inspect --plot` wrote


@dataclass(frozen=True, slots=True)
class Case:
    command: str  # the subcommand (a row of the table)
    name: str  # what is wrong, unique per command
    args: tuple[str, ...]  # the command line; "{d}" is the case folder
    setup: Setup | None = None
    names: str = ""  # the error line must name this (a file, an option); "" = any
    outcome: str = REJECT
    report: str = ""  # for REPORT: what the output must say
    output: str = "out"  # the path (in the case folder) the command may write

    @property
    def id(self) -> str:
        return f"{self.command}:{self.name}"

    def argv(self, folder: Path) -> list[str]:
        return [a.replace("{d}", str(folder)) for a in self.args]


# ------------------------------------------------------------------ inputs, copied per case
def copy_recording(name: str = "rec/acq0.mcap") -> Setup:
    def setup(folder: Path, assets: Assets) -> None:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(assets.recording, folder / name)

    return setup


def copy_asset(attribute: str, name: str) -> Setup:
    """One of the assets (a file or a folder) copied to ``name`` in the case folder."""

    def setup(folder: Path, assets: Assets) -> None:
        source = getattr(assets, attribute)
        if source.is_dir():
            shutil.copytree(source, folder / name)
        else:
            shutil.copyfile(source, folder / name)

    return setup


def copy_sessions(folder: Path, assets: Assets) -> None:
    shutil.copytree(assets.sessions, folder / "S")


def copy_dataset(folder: Path, assets: Assets) -> None:
    shutil.copytree(assets.dataset, folder / "D")


def both(*setups: Setup) -> Setup:
    def setup(folder: Path, assets: Assets) -> None:
        for one in setups:
            one(folder, assets)

    return setup


def write(name: str, data: bytes | str) -> Setup:
    def setup(folder: Path, assets: Assets) -> None:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            path.write_text(data)
        else:
            path.write_bytes(data)

    return setup


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of the Chunk records (opcode 0x06), walking the record framing."""
    offsets, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            offsets.append(pos)
        if opcode in (0x00, 0x02) or opcode > 0x0F:
            break
        pos += 9 + length
    return offsets


def damaged_recording(kind: str, where: float) -> Setup:
    """The recording cut at a fraction of its size, or one chunk's CRC field / compressed
    bytes flipped (``where`` picks the chunk)."""

    def setup(folder: Path, assets: Assets) -> None:
        data = bytearray(assets.recording.read_bytes())
        if kind == "cut":
            data = data[: int(len(data) * where)]
        else:
            offsets = chunk_offsets(bytes(data))
            start = offsets[min(int(where * len(offsets)), len(offsets) - 1)]
            (length,) = struct.unpack_from("<Q", data, start + 1)
            at = start + 9 + 24 if kind == "crc" else start + 9 + length - 16
            data[at] ^= 0x5A
        (folder / "S").mkdir()
        (folder / "S" / "acq0.mcap").write_bytes(bytes(data))

    return setup


def damaged_message(topic: str, change: Callable[[bytes], bytes]) -> Setup:
    """The recording with the 5th message of ``topic`` changed (``tests.faults.corpus``)."""

    def setup(folder: Path, assets: Assets) -> None:
        from tests.faults.corpus import rewrite

        seen = [0]

        def transform(this: str, data: bytes) -> bytes:
            if this != topic:
                return data
            seen[0] += 1
            return change(data) if seen[0] == 5 else data

        (folder / "S").mkdir()
        rewrite(assets.recording, folder / "S" / "acq0.mcap", transform)

    return setup


def _json_change(path: tuple[str, ...], value: object) -> Callable[[bytes], bytes]:
    def change(data: bytes) -> bytes:
        doc = json.loads(data)
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        return json.dumps(doc).encode()

    return change


def dataset_damage(kind: str) -> Setup:
    def setup(folder: Path, assets: Assets) -> None:
        copy_dataset(folder, assets)
        root = folder / "D"
        manifest = root / "manifest.json"
        doc = json.loads(manifest.read_text())
        parquet = sorted((root / "data").rglob("*.parquet"))[0]
        if kind == "manifest missing":
            manifest.unlink()
        elif kind == "manifest not JSON":
            manifest.write_text("{not json")
        elif kind == "manifest binary":
            manifest.write_bytes(b"\xff\xfe\x00\x01" * 16)
        elif kind == "manifest a list":
            manifest.write_text("[1, 2]")
        elif kind == "manifest other format":
            manifest.write_text(json.dumps({**doc, "format": "something else"}))
        elif kind == "schema_version 99":
            manifest.write_text(json.dumps({**doc, "schema_version": 99}))
        elif kind == "schema_version a string":
            manifest.write_text(json.dumps({**doc, "schema_version": "2"}))
        elif kind == "inputs not a list":
            manifest.write_text(json.dumps({**doc, "inputs": {"a": 1}}))
        elif kind == "files missing":
            manifest.write_text(json.dumps({k: v for k, v in doc.items() if k != "files"}))
        elif kind == "parquet truncated":
            parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
        elif kind == "parquet random":
            parquet.write_bytes(os.urandom(parquet.stat().st_size))
        elif kind == "parquet deleted":
            parquet.unlink()
        elif kind == "data folder deleted":
            shutil.rmtree(root / "data")
        elif kind == "states file deleted":
            next((root / "states").iterdir()).unlink()
        else:
            raise AssertionError(kind)

    return setup


DATASET_DAMAGE = (
    "manifest missing",
    "manifest not JSON",
    "manifest binary",
    "manifest a list",
    "manifest other format",
    "schema_version 99",
    "schema_version a string",
    "inputs not a list",
    "files missing",
    "parquet truncated",
    "parquet random",
    "parquet deleted",
    "data folder deleted",
    "states file deleted",
)


def sessions_folder(kind: str) -> Setup:
    def setup(folder: Path, assets: Assets) -> None:
        root = folder / "S"
        root.mkdir()
        if kind == "empty folder":
            return
        if kind == "no recordings":
            (root / "notes.txt").write_text("hello")
        elif kind == "a folder named x.mcap":
            (root / "x.mcap").mkdir()
        elif kind == "a broken link":
            (root / "x.mcap").symlink_to(root / "gone.mcap")
        elif kind == "a link loop":
            (root / "x.mcap").symlink_to(root / "x.mcap")
        elif kind == "a zero-length recording":
            (root / "x.mcap").write_bytes(b"")
        elif kind == "a random file":
            (root / "x.mcap").write_bytes(os.urandom(5000))
        elif kind == "magic only":
            (root / "x.mcap").write_bytes(b"\x89MCAP0\r\n")
        else:
            raise AssertionError(kind)

    return setup


SESSIONS_DAMAGE = (
    "empty folder",
    "no recordings",
    "a folder named x.mcap",
    "a broken link",
    "a link loop",
    "a zero-length recording",
    "a random file",
    "magic only",
)


def overrides(text: str | bytes) -> Setup:
    return both(copy_sessions, write("S/acq00.overrides.json", text))


# ------------------------------------------------------------------ the cases
FLOATS = ("nan", "inf", "-inf", "-1", "abc", "")
INTS = ("-1", "1.5", "abc", "")
PORTS = (*INTS, "70000")
REC = "{d}/rec/acq0.mcap"


@dataclass(slots=True)
class _Cases:
    cases: list[Case] = field(default_factory=list)

    def add(self, command: str, name: str, *args: str, **kw: object) -> None:
        self.cases.append(Case(command, name, (command, *args), **kw))  # type: ignore[arg-type]


def _option_edges(c: _Cases) -> None:
    """Every numeric option's edge values, refused by name (before anything starts)."""
    table: list[tuple[str, tuple[str, ...], Setup | None, str, tuple[str, ...]]] = [
        ("resync", (REC,), copy_recording(), "--latency-ms", FLOATS),
        ("resync", (REC,), copy_recording(), "--max-gap-ms", FLOATS),
        ("resync", (REC,), copy_recording(), "--time-scale", FLOATS),
        ("build", ("{d}/S", "--out", "{d}/out"), copy_sessions, "--seed", INTS),
        ("build", ("{d}/S", "--out", "{d}/out"), copy_sessions, "--workers", INTS),
        ("emulate", (), None, "--seed", INTS),
        ("emulate", (), None, "--time-scale", FLOATS),
        ("emulate", (), None, "--fps", FLOATS),
        ("emulate", (), None, "--duration", FLOATS),
        ("emulate", (), None, "--radio-port", PORTS),
        ("emulate", (), None, "--camera-port", PORTS),
        ("record", ("--out", "{d}/out", "--connect-timeout", "0.2"), None, "--duration", FLOATS),
        ("record", ("--out", "{d}/out"), None, "--connect-timeout", FLOATS),
        ("demo", ("--out", "{d}/out"), None, "--acquisitions", INTS),
        ("demo", ("--out", "{d}/out"), None, "--duration", FLOATS),
        ("demo", ("--out", "{d}/out"), None, "--time-scale", FLOATS),
        ("demo", ("--out", "{d}/out"), None, "--parallel", INTS),
        ("demo", ("--out", "{d}/out"), None, "--seed", INTS),
        ("demo", ("--out", "{d}/out"), None, "--workers", INTS),
        ("browse", ("{d}/S",), copy_sessions, "--port", PORTS),
        ("collect", ("--out", "{d}/out", "--connect-timeout", "0.2"), None, "--port", PORTS),
        (
            "collect",
            ("--out", "{d}/out", "--connect-timeout", "0.2", "--foxglove"),
            None,
            "--foxglove-port",
            PORTS,
        ),
        ("collect", ("--out", "{d}/out"), None, "--connect-timeout", FLOATS),
        ("map-controls", ("--out", "{d}/out"), None, "--timeout", FLOATS),
    ]
    for command, base, setup, option, values in table:
        for value in values:
            c.add(command, f"{option} {value!r}", *base, option, value, setup=setup, names=option)
    for fault in (
        "stm32_reboot_drops_link=maybe",
        "wifi_kbps=-5",
        "radio_loss=1.5",
        "radio_loss=nan",
        "drift_ppm=inf",
        "camera_drop",
        "no_such_fault=1",
        "tcp_hang_connects=-2",
    ):
        c.add("emulate", f"--fault {fault}", "--fault", fault, names=fault.split("=")[0])
    c.add("emulate", "unknown scenario", "--scenario", "nowhere", names="nowhere")
    c.add("emulate", "unknown pilot", "--pilot", "nobody", names="nobody")
    c.add("emulate", "--truth a file", "--truth", "{d}/t", setup=write("t", "x"), names="--truth")
    c.add("record", "--name too long", "--out", "{d}/out", "--name", "a" * 300, names="--name")
    for name in ("../../x", "..", "a/b", ".hidden", "tab\tname"):
        c.add("record", f"--name {name!r}", "--out", "{d}/out", "--name", name, names="--name")
    c.add("record", "unknown --pilot", "--out", "{d}/out", "--pilot", "ghost", names="ghost")
    c.add("demo", "unknown --pilot", "--out", "{d}/out", "--pilot", "ghost", names="ghost")
    for host in ("10.99.99.99", "no-such-host.invalid"):
        c.add(
            "browse",
            f"--host {host}",
            "{d}/S",
            "--host",
            host,
            "--port",
            "0",
            setup=copy_sessions,
            names=host,
        )
        c.add(
            "collect",
            f"--host {host}",
            "--out",
            "{d}/out",
            "--host",
            host,
            "--port",
            "0",
            names=host,
        )
    for bad in ("--bogus", "--out"):
        for command in ("build", "export", "inspect", "resync", "recover"):
            c.add(command, f"typer: {bad} alone", bad, names=bad)
    c.add("inspect", "typer: missing file", "{d}/none.mcap", names="none.mcap")
    c.add("browse", "typer: missing folder", "{d}/none", names="none")


def _overlaps(c: _Cases) -> None:
    """Outputs that are, contain or lie inside an input; existing outputs not ours."""

    def link(name: str, target: str) -> Setup:
        def setup(folder: Path, assets: Assets) -> None:
            (folder / name).symlink_to(folder / target)

        return setup

    def hard(name: str, target: str) -> Setup:
        def setup(folder: Path, assets: Assets) -> None:
            os.link(folder / target, folder / name)

        return setup

    ow = "--overwrite"
    for extra in ((), (ow,)):
        tag = " --overwrite" if extra else ""
        c.add(
            "build",
            f"--out is the input{tag}",
            "{d}/S",
            "--out",
            "{d}/S",
            *extra,
            setup=copy_sessions,
            names="--out",
            output="-",
        )
        c.add(
            "build",
            f"--out inside the input{tag}",
            "{d}/S",
            "--out",
            "{d}/S/ds",
            *extra,
            setup=copy_sessions,
            names="--out",
            output="-",
        )
        c.add(
            "export",
            f"--out is the dataset{tag}",
            "{d}/D",
            "--out",
            "{d}/D",
            *extra,
            setup=copy_dataset,
            names="--out",
            output="-",
        )
        c.add(
            "export",
            f"--out inside the dataset{tag}",
            "{d}/D",
            "--out",
            "{d}/D/x",
            *extra,
            setup=copy_dataset,
            names="--out",
            output="-",
        )
        for command in ("resync", "recover"):
            c.add(
                command,
                f"--out is the input{tag}",
                REC,
                "-o",
                REC,
                *extra,
                setup=copy_recording(),
                names="--out",
                output="-",
            )
            c.add(
                command,
                f"--out the folder holding the input{tag}",
                REC,
                "-o",
                "{d}/rec",
                *extra,
                setup=copy_recording(),
                names="--out",
                output="-",
            )
            c.add(
                command,
                f"--out a hard link to the input{tag}",
                REC,
                "-o",
                "{d}/h.mcap",
                *extra,
                setup=both(copy_recording(), hard("h.mcap", "rec/acq0.mcap")),
                names="--out",
                output="-",
            )
            c.add(
                command,
                f"--out another recording{tag}",
                REC,
                "-o",
                "{d}/rec/b.mcap",
                *extra,
                setup=both(copy_recording(), copy_recording("rec/b.mcap")),
                names="--out",
                output="-",
            )
            c.add(
                command,
                f"--out an existing text file{tag}",
                REC,
                "-o",
                "{d}/notes.txt",
                *extra,
                setup=both(copy_recording(), write("notes.txt", "mine")),
                names="--out",
                output="-",
            )
    c.add(
        "build",
        "--out contains the input",
        "{d}/S/acq00.mcap",
        "--out",
        "{d}/S",
        ow,
        setup=copy_sessions,
        names="--out",
        output="-",
    )
    c.add(
        "build",
        "--out a parent of the input",
        "{d}/S",
        "--out",
        "{d}",
        ow,
        setup=copy_sessions,
        names="--out",
        output="-",
    )
    c.add(
        "build",
        "--out a link to the input",
        "{d}/S",
        "--out",
        "{d}/L",
        ow,
        setup=both(copy_sessions, link("L", "S")),
        names="--out",
        output="-",
    )
    c.add(
        "build",
        "--out a folder that is not a dataset",
        "{d}/S",
        "--out",
        "{d}/mine",
        ow,
        setup=both(copy_sessions, write("mine/keep.txt", "x")),
        names="--out",
        output="-",
    )
    c.add(
        "build",
        "--out an existing file",
        "{d}/S",
        "--out",
        "{d}/f",
        ow,
        setup=both(copy_sessions, write("f", "x")),
        names="--out",
        output="-",
    )
    c.add(
        "build",
        "--config inside the dataset it replaces",
        "{d}/S",
        "--out",
        "{d}/D",
        ow,
        "--config",
        "{d}/D/build.toml",
        setup=both(copy_sessions, copy_dataset, write("D/build.toml", "seed = 1\n")),
        names="build.toml",
        output="-",
    )
    c.add(
        "export",
        "--out a parent of the dataset",
        "{d}/D",
        "--out",
        "{d}",
        ow,
        setup=copy_dataset,
        names="--out",
        output="-",
    )
    c.add(
        "export",
        "--out a link to the dataset",
        "{d}/D",
        "--out",
        "{d}/L",
        ow,
        setup=both(copy_dataset, link("L", "D")),
        names="--out",
        output="-",
    )
    c.add(
        "export",
        "--out a folder that is not an export",
        "{d}/D",
        "--out",
        "{d}/mine",
        ow,
        setup=both(copy_dataset, write("mine/keep.txt", "x")),
        names="--out",
        output="-",
    )
    c.add(
        "export",
        "--out an existing dataset",
        "{d}/D",
        "--out",
        "{d}/D2",
        ow,
        setup=both(copy_dataset, copy_asset("dataset", "D2")),
        names="--out",
        output="-",
    )
    c.add(
        "inspect",
        "--plot is the input",
        REC,
        "--plot",
        REC,
        setup=copy_recording(),
        names="--plot",
        output="-",
    )
    c.add(
        "inspect",
        "--plot the folder of the input",
        REC,
        "--plot",
        "{d}/rec",
        setup=copy_recording(),
        names="--plot",
        output="-",
    )
    c.add(
        "inspect",
        "--plot an existing text file",
        REC,
        "--plot",
        "{d}/notes.txt",
        setup=both(copy_recording(), write("notes.txt", "mine")),
        names="--plot",
        output="-",
    )
    c.add(
        "inspect",
        "--plot a PNG not ours",
        REC,
        "--plot",
        "{d}/photo.png",
        setup=both(copy_recording(), write("photo.png", b"\x89PNG\r\n\x1a\nphoto")),
        names="--plot",
        output="-",
    )
    c.add(
        "inspect",
        "--plot into a missing folder",
        REC,
        "--plot",
        "{d}/no/p.png",
        setup=copy_recording(),
        names="--plot",
        output="-",
    )
    c.add(
        "demo",
        "--out an existing file",
        "--out",
        "{d}/f",
        setup=write("f", "x"),
        names="--out",
        output="-",
    )
    c.add(
        "demo",
        "--out a folder that is not a demo's",
        "--out",
        "{d}/mine",
        setup=write("mine/keep.txt", "x"),
        names="--out",
        output="-",
    )
    c.add(
        "map-controls",
        "--out an existing text file",
        "--out",
        "{d}/notes.txt",
        setup=write("notes.txt", "mine"),
        names="--out",
        output="-",
    )
    c.add(
        "map-controls",
        "--out a folder",
        "--out",
        "{d}/f",
        setup=write("f/x", "mine"),
        names="--out",
        output="-",
    )
    # --overwrite replaces what the same command wrote, and says so
    c.add(
        "build",
        "--overwrite an earlier dataset",
        "{d}/S",
        "--out",
        "{d}/D",
        ow,
        "--workers",
        "1",
        "--no-progress",
        setup=both(copy_sessions, copy_dataset),
        outcome=REPORT,
        report="replaced",
        output="D",
    )
    c.add(
        "export",
        "--overwrite an earlier export",
        "{d}/D",
        "--out",
        "{d}/E",
        ow,
        setup=both(copy_dataset, copy_asset("export", "E")),
        outcome=REPORT,
        report="replaced",
        output="E",
    )
    c.add(
        "resync",
        "--overwrite an earlier resync",
        REC,
        "-o",
        "{d}/r.mcap",
        ow,
        setup=both(copy_recording(), copy_asset("resynced", "r.mcap")),
        outcome=REPORT,
        report="replaced",
        output="r.mcap",
    )
    c.add(
        "recover",
        "--overwrite an earlier recover",
        REC,
        "-o",
        "{d}/r.mcap",
        ow,
        setup=both(copy_recording(), copy_asset("recovered", "r.mcap")),
        outcome=REPORT,
        report="replaced",
        output="r.mcap",
    )
    c.add(
        "inspect",
        "--plot over an earlier plot",
        REC,
        "--plot",
        "{d}/p.png",
        setup=both(copy_recording(), copy_asset("plot", "p.png")),
        outcome=REPORT,
        report="replaced",
        output="p.png",
    )
    c.add(
        "resync",
        "without --overwrite an earlier resync",
        REC,
        "-o",
        "{d}/r.mcap",
        setup=both(copy_recording(), copy_asset("resynced", "r.mcap")),
        names="--overwrite",
        output="-",
    )


def _damaged_recordings(c: _Cases) -> None:
    cuts = (0.0, 0.002, 0.01, 0.05, 0.2, 0.4, 0.6, 0.8, 0.95, 0.999)
    for where in cuts:
        setup = damaged_recording("cut", where)
        name = f"recording cut at {where:.1%}"
        c.add("inspect", name, "{d}/S/acq0.mcap", setup=setup, names="acq0.mcap", output="-")
        c.add("resync", name, "{d}/S/acq0.mcap", "-o", "{d}/out", setup=setup, names="acq0.mcap")
        c.add(
            "build",
            name,
            "{d}/S",
            "--out",
            "{d}/out",
            "--workers",
            "1",
            "--no-progress",
            setup=setup,
            names="acq0.mcap",
        )
        c.add(
            "recover",
            name,
            "{d}/S/acq0.mcap",
            "-o",
            "{d}/out",
            setup=setup,
            outcome=REJECT_OR_REPORT,
            report="lost:",
            names="acq0.mcap",
        )
    for kind in ("crc", "data"):
        for where in (0.0, 0.3, 0.6, 0.99):
            setup = damaged_recording(kind, where)
            name = f"chunk {kind} flipped at {where:.0%}"
            report = "fails its CRC" if kind == "crc" else ""
            c.add(
                "inspect",
                name,
                "{d}/S/acq0.mcap",
                setup=setup,
                names="acq0.mcap",
                outcome=REPORT if kind == "crc" else REJECT,
                report=report,
                output="-",
            )
            c.add(
                "resync", name, "{d}/S/acq0.mcap", "-o", "{d}/out", setup=setup, names="acq0.mcap"
            )
            c.add(
                "build",
                name,
                "{d}/S",
                "--out",
                "{d}/out",
                "--workers",
                "1",
                "--no-progress",
                setup=setup,
                names="acq0.mcap",
            )
            c.add(
                "recover",
                name,
                "{d}/S/acq0.mcap",
                "-o",
                "{d}/out",
                setup=setup,
                outcome=REPORT,
                report="damaged chunks dropped",
            )

    messages: dict[str, tuple[str, Callable[[bytes], bytes]]] = {
        "a log block message not JSON": ("/stm32/range", lambda d: b"{not json"),
        "a /sync/match message not JSON": ("/sync/match", lambda d: b"{not json"),
        "a log block field of the wrong type": (
            "/stm32/range",
            _json_change(("range", "front"), "near"),
        ),
        "a frame status of the wrong type": ("/camera/frame", _json_change(("status",), 5)),
    }
    for name, (topic, change) in messages.items():
        setup = damaged_message(topic, change)
        args = ("{d}/S/acq0.mcap",)
        if "not JSON" in name:
            c.add(
                "inspect",
                name,
                *args,
                setup=setup,
                outcome=REPORT,
                report="undecodable",
                output="-",
            )
        c.add(
            "resync",
            name,
            *args,
            "-o",
            "{d}/out",
            setup=setup,
            names="acq0.mcap",
            outcome=REPORT if "sync" in name else REJECT,
            report="wrote",
        )
        c.add(
            "build",
            name,
            "{d}/S",
            "--out",
            "{d}/out",
            "--workers",
            "1",
            "--no-progress",
            setup=setup,
            names="acq0.mcap",
        )


def _files_handed_in(c: _Cases) -> None:
    build = ("{d}/S", "--out", "{d}/out", "--workers", "1", "--no-progress")
    configs: dict[str, str | bytes] = {
        "binary": b"\xff\xfe\x00\x01\x02" * 20,
        "not TOML": "[collision\nthreshold_mm = ",
        "wrong type": '[collision]\nthreshold_mm = "near"\n',
        "unknown key": "[collision]\nthreshold_m = 2\n",
        "NaN": "[collision]\nthreshold_mm = nan\n",
        "negative": "[collision]\nthreshold_mm = -5\n",
    }
    for name, text in configs.items():
        c.add(
            "build",
            f"--config {name}",
            *build,
            "--config",
            "{d}/c.toml",
            setup=both(copy_sessions, write("c.toml", text)),
            names="c.toml",
        )
    c.add(
        "build",
        "--config a folder",
        *build,
        "--config",
        "{d}/S",
        setup=copy_sessions,
        names="config",
    )
    c.add(
        "build",
        "--config missing",
        *build,
        "--config",
        "{d}/none.toml",
        setup=copy_sessions,
        names="none.toml",
    )
    c.add(
        "build",
        "--card-template binary",
        *build,
        "--card-template",
        "{d}/t.md",
        setup=both(copy_sessions, write("t.md", b"\xff\xfe\x00" * 9)),
        names="t.md",
    )
    c.add(
        "build",
        "--card-template missing",
        *build,
        "--card-template",
        "{d}/none.md",
        setup=copy_sessions,
        names="none.md",
    )

    def sidecar(frames: object, **extra: object) -> str:
        return json.dumps({"version": 1, "acquisition_id": "acq00", "frames": frames, **extra})

    sidecars: dict[str, str | bytes] = {
        "not JSON": "{frames",
        "binary": b"\xff\xfe\x00\x01" * 8,
        '"deleted": "no"': sidecar({"3": {"deleted": "no"}}),
        '"deleted": 1': sidecar({"3": {"deleted": 1}}),
        "collision 7": sidecar({"3": {"collision": 7}}),
        "collision true": sidecar({"3": {"collision": True}}),
        "unknown frame key": sidecar({"3": {"colision": 1}}),
        "unknown top-level key": sidecar({}, edits={}),
        "a list": json.dumps([1, 2]),
        "frame seq not a number": sidecar({"x": {"deleted": True}}),
        "frames a list": sidecar([1]),
        "version 2": json.dumps({"version": 2, "acquisition_id": "acq00", "frames": {}}),
        "another acquisition": json.dumps({"version": 1, "acquisition_id": "b", "frames": {}}),
    }
    for name, text in sidecars.items():
        c.add(
            "build",
            f"overrides {name}",
            *build,
            setup=overrides(text),
            names="acq00.overrides.json",
        )
    c.add(
        "build",
        "overrides of frames that do not exist",
        *build,
        setup=overrides(sidecar({"9999": {"deleted": True}, "3": {"collision": 1}})),
        outcome=REPORT,
        report="match no frame",
    )
    record = ("--out", "{d}/out", "--connect-timeout", "0.2")
    metas: dict[str, tuple[str, ...]] = {
        "--meta with a newline": ("--meta", "notes=a\nb"),
        "--meta without =": ("--meta", "light"),
        "--meta unknown key": ("--meta", "colour=red"),
        "--meta reserved record": ("--meta", "sync.x=1"),
        "--meta bad light": ("--meta", "light=purple"),
    }
    for name, extra in metas.items():
        c.add("record", name, *record, *extra, names="--meta" if "newline" in name else "")
        c.add("collect", name, *record, *extra, names="--meta" if "newline" in name else "")
    meta_files: dict[str, str | bytes] = {
        "binary": b"\xff\xfe\x00\x01" * 8,
        "not TOML": "light = ",
        "a newline in a value": 'notes = "a\\nb"\n',
        "a table of tables": "[emulator.x]\ny = 1\n",
    }
    for name, text in meta_files.items():
        c.add(
            "record",
            f"--meta-file {name}",
            *record,
            "--meta-file",
            "{d}/m.toml",
            setup=write("m.toml", text),
            names="m.toml" if name != "a table of tables" else "",
        )
    c.add(
        "record",
        "--pilot-config binary",
        *record,
        "--pilot",
        "gamepad",
        "--pilot-config",
        "{d}/p.toml",
        setup=write("p.toml", b"\xff\xfe\x00" * 5),
        names="p.toml",
    )
    c.add(
        "collect",
        "--config binary",
        *record,
        "--config",
        "{d}/c.toml",
        setup=write("c.toml", b"\xff\xfe\x00" * 5),
        names="c.toml",
    )


def _datasets_and_folders(c: _Cases) -> None:
    for kind in DATASET_DAMAGE:
        c.add("export", kind, "{d}/D", "--out", "{d}/out", setup=dataset_damage(kind), names="D")
        c.add(
            "browse",
            kind,
            "{d}/D",
            "--port",
            "0",
            setup=dataset_damage(kind),
            names="D",
            output="-",
        )
    for kind in SESSIONS_DAMAGE:
        c.add(
            "build",
            f"sessions: {kind}",
            "{d}/S",
            "--out",
            "{d}/out",
            "--workers",
            "1",
            "--no-progress",
            setup=sessions_folder(kind),
            names="S",
        )
        c.add(
            "browse",
            f"sessions: {kind}",
            "{d}/S",
            "--port",
            "0",
            setup=sessions_folder(kind),
            names="S",
            output="-",
        )
    c.add("export", "not a folder", "{d}/f", "--out", "{d}/out", setup=write("f", "x"), names="f")
    c.add(
        "export",
        "--out named like an acquisition",
        "{d}/D",
        "--out",
        "{d}/acquisitions",
        setup=copy_dataset,
        names="acquisition",
    )


def all_cases() -> list[Case]:
    c = _Cases()
    for family in (
        _option_edges,
        _overlaps,
        _damaged_recordings,
        _files_handed_in,
        _datasets_and_folders,
    ):
        family(c)
    ids = [case.id for case in c.cases]
    assert len(ids) == len(set(ids)), [i for i in ids if ids.count(i) > 1]
    return c.cases


def snapshot(folder: Path) -> dict[str, str]:
    """Every path below ``folder``: file -> size + bytes digest, folder -> "dir", link -> target."""
    import hashlib

    found: dict[str, str] = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            path = Path(root) / name
            rel = path.relative_to(folder).as_posix()
            if path.is_symlink():
                found[rel] = f"link {path.readlink()}"
            elif path.is_dir():
                found[rel] = "dir"
            else:
                found[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def iter_outside(before: dict[str, str], after: dict[str, str], output: str) -> Iterator[str]:
    """Paths changed, added or removed that are not the output or below it."""

    def inside(rel: str) -> bool:
        return output != "-" and (rel == output or rel.startswith(output + "/"))

    for rel in sorted(set(before) | set(after)):
        if before.get(rel) != after.get(rel) and not inside(rel):
            yield rel
