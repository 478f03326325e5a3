"""Pure. The page's texts from values: the acquisition's summary card and the session's table
(HTML), the link / sync line (markdown); NaN prints as a dash."""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Summary:
    acquisition_id: str
    seconds: float
    frames: int
    matched_share: float
    collision_share: float
    zero_yaw_share: float
    anomalies: int
    link_losses: int
    decided: str = ""  # "", "kept", "discarded"


def _pct(x: float) -> str:
    return "–" if x != x else f"{100.0 * x:.1f} %"


def _num(x: float, fmt: str) -> str:
    return "–" if x != x else format(x, fmt)


def summary_html(summary: Summary) -> str:
    decided = f" — <b>{summary.decided}</b>" if summary.decided else ""
    return (
        f"<div id='summary-card' style='border:1px solid #aaa;border-radius:6px;"
        f"padding:6px;margin:4px 8px'><b>{html.escape(summary.acquisition_id)}</b>"
        f"{decided}<br>duration {summary.seconds:.1f} s · frames {summary.frames}<br>"
        f"matched {_pct(summary.matched_share)} · collision "
        f"{_pct(summary.collision_share)} · zero yaw {_pct(summary.zero_yaw_share)}<br>"
        f"anomalies {summary.anomalies} · link losses {summary.link_losses}</div>"
    )


def acquisitions_html(rows: Sequence[tuple[str, str, str]]) -> str:
    """(id, status, characteristics) rows; a note when there are none."""
    body = "".join(
        f"<tr><td>{html.escape(acq)}</td><td>{html.escape(status)}</td>"
        f"<td>{html.escape(notes)}</td></tr>"
        for acq, status, notes in rows
    )
    return (
        "<table id='acquisitions' style='width:100%;font-size:0.85em'><tr><th>id</th>"
        f"<th>status</th><th>characteristics</th></tr>{body}</table>"
        if rows
        else "<i>no acquisition yet in this session</i>"
    )


def sync_markdown(s: dict[str, float]) -> str:
    return (
        f"**link** log {_num(s['log_pct'], '.0f')} % of expected (loss "
        f"{_num(s['loss_pct'], '.1f')} %) · camera {_num(s['fps'], '.1f')} fps · last frame "
        f"{_num(s['frame_age_s'], '.2f')} s ago  \n"
        f"**sync** tick rate {_num(s['tick_hz'], '.2f')} Hz · epoch "
        f"{_num(s['epoch'], '.0f')} · drift {_num(s['drift_ppm'], '.0f')} ppm · unmatched "
        f"{_num(s['unmatched_pct'], '.1f')} %"
    )
