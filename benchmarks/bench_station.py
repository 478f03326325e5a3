"""Collection station: frame received by the recorder -> rendered in Chromium, p50/p95, at the
paper's 10 frame/s and at 4x (target p95 <= 100 ms); and the recorder's headroom with the
console open against closed, same run (target: open >= 90 % of closed).

Real processes on loopback: ``emulate --time-scale K`` and ``collect``; Debian's headless
Chromium through Playwright. Latency: every new camera picture of the page (a MutationObserver
on the whole page, then ``img.decode()`` and a paint) is named by the CRC-32 of its bytes;
"received" is the ``/camera/image`` log time with that CRC in the acquisition's MCAP (the
wall clock Chromium's ``performance.timeOrigin + now()`` reads too; the unmodified emulator's
pictures are all distinct, a CRC seen twice is dropped). Baseline, same run: the same JPEGs at
the same rate set on a bare viser page with one image (``show_jpeg``, as the station), same
watcher: the display path's own floor. Frame rate: pictures shown per s against sent per s.
Headroom: the replay emulator at each scale, one acquisition of ``--wall-s`` with no tab or one
tab open; "lossless" = every frame and log packet the emulator sent between the acquisition's
first and last one is in it (JPEG CRC-32, tick); and the station's CPU seconds per simulated s.

    .venv/bin/python benchmarks/bench_station.py                # latency 1x, 4x; headroom
    .venv/bin/python benchmarks/bench_station.py --quick        # 1x latency, one scale
    .venv/bin/python benchmarks/bench_station.py --latency-only # latency 1x, 4x
    .venv/bin/python benchmarks/bench_station.py --quick --latency-only \
        --variants "" FRUSTUM_PERIOD_S=inf PLOT_PERIOD_S=1  # 1x, one run per console variant

A variant sets float constants of the station's console module (``_station_variant.py``); the
bare-page baseline runs once per scale, on the first variant's pictures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from _flights import REPLAY_EMULATE, cpu_seconds, write_result
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

from dronet_collect import flights as emulated
from schemas import topics

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader", "--no-first-run", "--disable-background-networking",
]  # fmt: skip
READY = "collect ready url="
TARGET_P95_MS = 100.0
WATCH_JS = """() => {
  // Every new camera picture: [CRC-32 of its bytes, wall ms once decoded and painted].
  window.__shown = [];
  const table = new Uint32Array(256).map((_, n) => {
    let c = n; for (let k = 0; k < 8; k++) c = c & 1 ? 0xEDB88320 ^ (c >>> 1) : c >>> 1;
    return c >>> 0;
  });
  const crc32 = (b) => {
    let c = 0xFFFFFFFF;
    for (let i = 0; i < b.length; i++) c = table[(c ^ b[i]) & 0xFF] ^ (c >>> 8);
    return (c ^ 0xFFFFFFFF) >>> 0;
  };
  const seen = (img) => {
    const src = img.src, bytes = fetch(src).then(r => r.arrayBuffer());
    img.decode().then(() => requestAnimationFrame(() => {
      const t = performance.timeOrigin + performance.now();
      bytes.then(b => window.__shown.push([crc32(new Uint8Array(b)), t])).catch(() => {});
    })).catch(() => {});
  };
  new MutationObserver((records) => {
    for (const r of records) {
      const nodes = r.type === "attributes" ? [r.target] : Array.from(r.addedNodes);
      for (const n of nodes) {
        const imgs = n.tagName === "IMG" ? [n] : (n.querySelectorAll ? n.querySelectorAll("img")
                                                      : []);
        for (const img of imgs) if (img.src.startsWith("blob:")) seen(img);
      }
    }
  }).observe(document.body, {subtree: true, childList: true, attributes: true,
                             attributeFilter: ["src"]});
}"""


VARIANT = ROOT / "benchmarks" / "_station_variant.py"


class Station:
    def __init__(
        self, emulator: emulated.EmulatorProcess, out: Path, scale: float, variant: str = ""
    ) -> None:
        program = [sys.executable, str(VARIANT), variant] if variant else emulated.dronet_command()
        command = [*program, "collect", "--out", str(out), "--port", "0"]
        command += ["--radio", emulator.radio_uri, "--camera", emulator.camera_uri]
        command += ["--meta", f"emulator.time_scale={scale:g}", "--connect-timeout", "30"]
        self.proc = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT
        )
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith(READY):
                self.url = line.removeprefix(READY).split()[0]
                break
        else:
            raise RuntimeError("collect exited before it was ready")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(60)


def _images(path: Path) -> list[tuple[int, int, bytes]]:
    """(CRC-32, host receive ns, JPEG) of every ``/camera/image`` of an MCAP."""
    out = []
    with path.open("rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[topics.CAMERA_IMAGE]):
            image = CompressedImage()
            image.ParseFromString(message.data)
            out.append((zlib.crc32(image.data), message.log_time, bytes(image.data)))
    return out


def _figures(sent: dict[int, int], shown: list[list[float]], seconds: float) -> dict[str, Any]:
    """Latency of each picture shown whose CRC was sent once (wall ms), rates over ``seconds``."""
    first: dict[int, float] = {}
    for crc, t_ms in shown:
        first.setdefault(int(crc), t_ms)
    lat = np.array([t - sent[c] / 1e6 for c, t in first.items() if c in sent], np.float64)
    return {
        "frames_sent": len(sent),
        "frames_shown": int(lat.shape[0]),
        "sent_per_s": len(sent) / seconds,
        "shown_per_s": lat.shape[0] / seconds,
        "shown_share": lat.shape[0] / len(sent) if sent else float("nan"),
        "p50_ms": float(np.percentile(lat, 50)) if lat.size else None,
        "p95_ms": float(np.percentile(lat, 95)) if lat.size else None,
        "max_ms": float(lat.max()) if lat.size else None,
    }


def _unique(images: list[tuple[int, int, bytes]]) -> dict[int, int]:
    counts = Counter(crc for crc, _, _ in images)
    return {crc: t for crc, t, _ in images if counts[crc] == 1}


def _record(page: Any, seconds: float) -> None:
    page.get_by_role("button", name="● Record").click()
    page.wait_for_function("() => document.body.innerText.includes('REC acq-')", timeout=60_000)
    time.sleep(seconds)
    page.get_by_role("button", name="■ Stop").click()
    page.wait_for_function(
        "() => (document.querySelector('#summary-card') || {innerText: ''})"
        ".innerText.includes('duration')",
        timeout=120_000,
    )
    page.get_by_role("button", name="Keep").click()


def latency(
    tmp: Path, browser: Any, scale: float, seconds: float, variant: str = ""
) -> dict[str, Any]:
    """Station: the emulator's frame received (the MCAP's log time) -> painted in Chromium."""
    name = f"{scale:g}x-{zlib.crc32(variant.encode()):08x}"
    emulator = emulated.start_emulator(
        ["--time-scale", f"{scale:g}"], tmp / f"lat{name}.truth", tmp / f"lat{name}.log"
    )
    session = tmp / f"latency-{name}"
    station = Station(emulator, session, scale, variant)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(station.url)
        page.wait_for_function("() => document.body.innerText.includes('frame ')", timeout=60_000)
        page.evaluate(WATCH_JS)
        _record(page, seconds)
        shown = page.evaluate("() => window.__shown")
        page.close()
    finally:
        station.stop()
        emulator.stop()
    images = _images(next(session.glob("acq-*.mcap")))
    span_s = (images[-1][1] - images[0][1]) / 1e9 if len(images) > 1 else seconds
    return {"time_scale": scale, "path": "station", "variant": variant or "as is",
            **_figures(_unique(images), shown, span_s), "jpegs": images}  # fmt: skip


def baseline(browser: Any, images: list[tuple[int, int, bytes]], fps: float) -> dict[str, Any]:
    """The floor of the display path: a bare viser page with one image, the same JPEG bytes set
    at the same rate from this process (``show_jpeg``, as the station), same watcher."""
    import viser

    from labeling.browse.view import show_jpeg

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    handle = server.gui.add_image(np.zeros((244, 324, 3), np.uint8), label="camera", format="jpeg")
    sent: dict[int, int] = {}
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(f"http://127.0.0.1:{server.get_port()}/")
        page.wait_for_selector('img[src^="blob:"]', timeout=60_000)
        page.evaluate(WATCH_JS)
        period = 1.0 / fps
        start = time.perf_counter()
        for i, (crc, _t, jpeg) in enumerate(images):
            delay = start + i * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            sent[crc] = time.time_ns()
            with server.atomic():
                show_jpeg(handle, jpeg)
        seconds = time.perf_counter() - start
        time.sleep(1.0)
        shown = page.evaluate("() => window.__shown")
        page.close()
    finally:
        server.stop()
    counts = Counter(crc for crc, _, _ in images)
    unique = {crc: t for crc, t in sent.items() if counts[crc] == 1}
    return {"path": "bare viser page", **_figures(unique, shown, seconds)}


def _kept(mcap: Path, truth: Path) -> dict[str, Any]:
    """Sent vs kept between the acquisition's first and last frame / log packet."""
    frames = pq.read_table(truth / "frames.parquet", columns=["jpeg_crc32"]).column(0)
    samples = pq.read_table(truth / "samples.parquet", columns=["tick"]).column(0)
    sent_crcs = [int(c) for c in frames.to_pylist()]
    sent_ticks = [int(t) & 0xFFFFFF for t in samples.to_pylist()]
    crcs: Counter[int] = Counter()
    ticks: Counter[int] = Counter()
    with mcap.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            if channel.topic == topics.CAMERA_IMAGE:
                image = CompressedImage()
                image.ParseFromString(message.data)
                crcs[zlib.crc32(image.data)] += 1
            elif (
                channel.topic.startswith(topics.STM32_PREFIX) and channel.topic != topics.STM32_POSE
            ):
                ticks[int(json.loads(message.data)["tick_raw"])] += 1

    def window(sent: list[int], kept: Counter[int]) -> tuple[int, int]:
        idx = [i for i, v in enumerate(sent) if v in kept]
        if not idx:
            return len(sent), 0
        span = sent[idx[0] : idx[-1] + 1]
        return len(span), sum((Counter(span) & kept).values())

    f_sent, f_kept = window(sent_crcs, crcs)
    s_sent, s_kept = window(sent_ticks, ticks)
    return {"frames_sent": f_sent, "frames_kept": f_kept, "samples_sent": s_sent,
            "samples_kept": s_kept, "lossless": f_sent == f_kept and s_sent == s_kept}  # fmt: skip


def headroom(tmp: Path, browser: Any, scale: float, wall_s: float, console: bool) -> dict[str, Any]:
    name = f"head{scale:g}{'open' if console else 'closed'}"
    emulator = emulated.start_emulator(
        ["--time-scale", f"{scale:g}", "--scenario", "u-turn"],
        tmp / f"{name}.truth",
        tmp / f"{name}.log",
        program=[sys.executable, str(REPLAY_EMULATE)],
    )
    session = tmp / name
    station = Station(emulator, session, scale)
    page = None
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(station.url)
        page.wait_for_function("() => document.body.innerText.includes('frame ')", timeout=60_000)
        page.get_by_role("button", name="● Record").click()
        page.wait_for_function("() => document.body.innerText.includes('REC acq-')", timeout=60_000)
        if not console:
            page.close()
            page = None
        cpu0, t0 = cpu_seconds(station.proc.pid), time.perf_counter()
        time.sleep(wall_s)
        cpu, elapsed = cpu_seconds(station.proc.pid) - cpu0, time.perf_counter() - t0
        if page is None:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(station.url)
            page.wait_for_function(
                "() => document.body.innerText.includes('REC acq-')", timeout=60_000
            )
        page.get_by_role("button", name="■ Stop").click()
        page.wait_for_function(
            "() => (document.querySelector('#summary-card') || {innerText: ''})"
            ".innerText.includes('duration')",
            timeout=120_000,
        )
        page.close()
    finally:
        station.stop()
        emulator.stop()
    result = _kept(next(session.glob("acq-*.mcap")), emulator.truth)
    return {"time_scale": scale, "console_open": console, "wall_s": elapsed,
            "station_cpu_s_per_sim_s": cpu / (elapsed * scale), **result}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--latency-only", action="store_true", help="skip the headroom runs")
    parser.add_argument("--seconds", type=float, default=30.0, help="wall s per latency run")
    parser.add_argument("--wall-s", type=float, default=20.0, help="wall s per headroom run")
    parser.add_argument("--scales", type=float, nargs="*", default=[10.0, 20.0, 30.0])
    parser.add_argument(
        "--variants", nargs="*", default=[""], help="console constants per run, NAME=V,..."
    )
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    results: dict[str, Any] = {"latency": [], "headroom": []}
    with tempfile.TemporaryDirectory(prefix="bench-station-") as tmp_name, sync_playwright() as p:
        tmp = Path(tmp_name)
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        for scale in (1.0,) if args.quick else (1.0, 4.0):
            base: dict[str, Any] | None = None
            for variant in args.variants:
                row = latency(tmp, browser, scale, args.seconds, variant)
                jpegs = row.pop("jpegs")
                if base is None:
                    base = baseline(browser, jpegs, 10.0 * scale)
                    print(json.dumps(base), flush=True)
                row["baseline"] = base
                if row["p50_ms"] is not None and base["p50_ms"] is not None:
                    row["station_over_baseline_p50_ms"] = row["p50_ms"] - base["p50_ms"]
                results["latency"].append(row)
                print(json.dumps(row), flush=True)
        for scale in [] if args.latency_only else args.scales[:1] if args.quick else args.scales:
            for console in (False, True):
                row = headroom(tmp, browser, scale, args.wall_s, console)
                results["headroom"].append(row)
                print(json.dumps(row), flush=True)
        browser.close()
    best = {
        open_: max(
            (r["time_scale"] for r in results["headroom"]
             if r["console_open"] is open_ and r["lossless"]), default=0.0,
        )
        for open_ in (False, True)
    }  # fmt: skip
    results["lossless_scale"] = {"closed": best[False], "open": best[True]}
    results["target_p95_ms"] = TARGET_P95_MS
    print(json.dumps(results["lossless_scale"]))
    print(f"wrote {write_result('station', results)}")


if __name__ == "__main__":
    main()
