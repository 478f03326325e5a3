"""Adapter. The page's keyboard: a script viser replays to every tab sends the held keys
(``"k1,k2|n"``) through a hidden text input, re-sent every ``KEY_REFRESH_MS`` while held (blur
or a hidden tab releases all). K and space are kill."""

from __future__ import annotations

import json
from typing import Any

import viser
from viser._messages import RunJavascriptMessage

from collector.pilot.keys import canonical_key

FLY_KEYS = ("w", "a", "s", "d", "q", "e", "r", "f", "shift", "k", " ")  # held; k, space: kill
KEY_REFRESH_MS = 200  # the page re-sends held keys this often; silence = released

_KEYS_JS = """
if (window.__dronetKeys) return; window.__dronetKeys = true;
const UUID = %(uuid)s, FLY = new Set(%(keys)s), KILL = new Set(["k", " "]);
const held = new Set(); let n = 0;
function send() {
  const m = window.__viserMutable;
  if (!m) return;
  n += 1;
  m.sendMessage({type: "GuiUpdateMessage", uuid: UUID,
                 updates: {value: Array.from(held).sort().join(",") + "|" + n}});
}
function typing(e) {
  const t = e.target;
  return t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.isContentEditable);
}
window.addEventListener("keydown", (e) => {
  const k = e.key.toLowerCase();
  if (!FLY.has(k) || typing(e) || e.ctrlKey || e.metaKey || e.altKey) return;
  if (KILL.has(k)) { e.preventDefault(); e.stopPropagation(); }  // never a focused button
  if (!held.has(k)) { held.add(k); send(); }
}, true);
window.addEventListener("keyup", (e) => {
  if (held.delete(e.key.toLowerCase())) send();
}, true);
function releaseAll() { if (held.size) { held.clear(); send(); } }
window.addEventListener("blur", releaseAll);
document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll(); });
setInterval(() => { if (held.size) send(); }, %(refresh)d);
"""


def install_keys_script(server: viser.ViserServer, handle: Any) -> None:
    """Send the script once; ``handle`` is the hidden text input it writes."""
    source = _KEYS_JS % {
        "uuid": json.dumps(handle._impl.uuid),
        "keys": json.dumps(FLY_KEYS),
        "refresh": KEY_REFRESH_MS,
    }
    server.gui._websock_interface.queue_message(RunJavascriptMessage(source=source))


def held_keys(value: str) -> tuple[str, ...]:
    """The canonical key names in the page's ``"k1,k2|n"`` message (``" "`` is ``space``)."""
    names = value.split("|", 1)[0]
    return tuple(canonical_key(k) for k in names.split(",") if k)
