"""Offline Meshcat scenes: record commands without a server, write one HTML file.

:class:`RecordingWindow` stands in for meshcat's ``ViewerWindow``: a
``meshcat.Visualizer(window=RecordingWindow())`` accepts the usual
``set_object``/``set_transform``/``set_property`` calls and keeps each command
as the msgpack bytes a server would have forwarded to the browser.
:func:`html_page` embeds meshcat's JavaScript bundle and replays those bytes in
order, decoding them synchronously (meshcat's own ``static_html`` uses
asynchronous ``fetch`` calls whose order is not guaranteed, and an animation
must be bound after the objects it moves exist). No network access is needed
to open the page.

A large ``set_object`` that repeats an earlier one but for plain values (its path, the
agent's colours, the uuids meshcat draws at random) is not written twice: the page keeps
the first one decoded (``fleetKeep``) and replays a structured clone of it with those values
patched in (``fleetCopy``). Three UR5s then carry their meshes once (a 16-frame replay
of ``demos/ur5_fleet.toml``: 7.9 MB before, 3.3 MB after; its full run's 241 frames: 4.2 MB).
"""

from __future__ import annotations

import base64
import functools
import hashlib
import html
import json
import math
from pathlib import Path

import meshcat
import umsgpack

_DECODER = """
function fleetCommand(s) {
  const b = atob(s);
  const a = new Uint8Array(b.length);
  for (let i = 0; i < b.length; i++) a[i] = b.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}
const fleetKept = {};
function fleetKeep(s, key) {
  const handle = viewer.handle_command;
  viewer.handle_command = function (cmd) { fleetKept[key] = structuredClone(cmd); handle.call(viewer, cmd); };
  try { fleetCommand(s); } finally { viewer.handle_command = handle; }
}
function fleetCopy(key, patch) {
  const cmd = structuredClone(fleetKept[key]);
  for (const [keys, value] of patch) {
    let o = cmd;
    for (let i = 0; i < keys.length - 1; i++) o = o[keys[i]];
    o[keys[keys.length - 1]] = value;
  }
  viewer.handle_command(cmd);
}
"""

SHARE_MIN_BYTES = 20_000  # set_object commands at least this large are written once if they repeat

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#fleet-legend {{ position: fixed; left: 8px; top: 8px; padding: 6px 10px; background: rgba(255,255,255,0.85);
  font: 13px sans-serif; border-radius: 4px; pointer-events: none; }}
#fleet-legend span {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px; vertical-align: -1px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>{legend}
<script>{bundle}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{decoder}
{commands}
</script>
</body>
</html>
"""


@functools.lru_cache(maxsize=1)
def _bundle() -> str:
    dist = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return dist.read_text(encoding="utf-8")


class RecordingWindow:
    """Collects packed Meshcat commands in call order (``commands``: list of bytes)."""

    web_url = None

    def __init__(self) -> None:
        self.commands: list[bytes] = []

    def send(self, command) -> None:
        """Pack and keep one command (the same bytes meshcat's client would send)."""
        self.commands.append(umsgpack.packb(command.lower()))


def recording_visualizer() -> tuple[meshcat.Visualizer, RecordingWindow]:
    """A Meshcat visualizer that records instead of sending, and its window."""
    window = RecordingWindow()
    return meshcat.Visualizer(window=window), window


def _b64(packed: bytes) -> str:
    return base64.b64encode(packed).decode("ascii")


def command_js(packed: bytes) -> str:
    """The page's JavaScript line replaying one packed command."""
    return f'fleetCommand("{_b64(packed)}");\n'


def legend_html(entries) -> str:
    """A fixed box naming each agent next to its colour; ``entries``: (name, 0xRRGGBB, note)."""
    if not entries:
        return ""
    rows = "".join(
        f'<div><span style="background:#{color:06x}"></span>{html.escape(name)}'
        f"{html.escape(note)}</div>"
        for name, color, note in entries
    )
    return f'\n<div id="fleet-legend">{rows}</div>'


def _payload_key(cmd) -> str | None:
    """A digest of a decoded command's binary payloads (meshes, vertex arrays), None if it has none."""
    h, found = hashlib.sha256(), False

    def walk(x) -> None:
        nonlocal found
        if isinstance(x, dict):
            for k, v in x.items():
                h.update(str(k).encode())
                walk(v)
        elif isinstance(x, list):
            h.update(b"[%d" % len(x))
            for v in x:
                walk(v)
        elif isinstance(x, bytes | umsgpack.Ext):
            found = True
            h.update(x if isinstance(x, bytes) else b"%d" % x.type + x.data)

    walk(cmd)
    return h.hexdigest() if found else None


def _patch(a, b, keys: list, out: list) -> bool:
    """Append to ``out`` every (key path, value of b) where b differs from a in a plain value (str, int,
    finite float, bool); False if they differ in anything else (structure, binary payloads)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_patch(a[k], b[k], [*keys, k], out) for k in a)
    if isinstance(a, list):
        return (isinstance(b, list) and len(a) == len(b)
                and all(_patch(x, y, [*keys, i], out) for i, (x, y) in enumerate(zip(a, b, strict=True))))
    if type(a) is not type(b):
        return False
    if a == b:
        return True
    if isinstance(b, str | bool | int) or (isinstance(b, float) and math.isfinite(b)):
        out.append((keys, b))
        return True
    return False


def command_lines(commands: list[bytes]) -> list[str]:
    """The page's JavaScript lines for ``commands``: each one's :func:`command_js`, except a large
    ``set_object`` repeating an earlier one but for plain values, which becomes a ``fleetCopy`` of it
    (module docstring)."""
    lines: list[str] = []
    kept: dict[str, tuple[int, dict]] = {}  # payload digest -> (line of the first, its decoded command)
    commands_first: dict[int, bytes] = {}  # line -> packed command of each first one
    for packed in commands:
        cmd = umsgpack.unpackb(packed) if len(packed) >= SHARE_MIN_BYTES else None
        key = _payload_key(cmd) if isinstance(cmd, dict) and cmd.get("type") == "set_object" else None
        patch: list = []
        if key is not None and key in kept and _patch(kept[key][1], cmd, [], patch):
            first = kept[key][0]
            lines[first] = f'fleetKeep("{_b64(commands_first[first])}", {first});\n'
            text = json.dumps(patch, separators=(",", ":")).replace("<", "\\u003c")  # never a "</script>"
            lines.append(f"fleetCopy({first}, {text});\n")
            continue
        if key is not None and key not in kept:
            kept[key] = (len(lines), cmd)
            commands_first[len(lines)] = packed
        lines.append(command_js(packed))
    return lines


def html_page(commands: list[bytes], title: str = "fleet replay", legend=()) -> str:
    """A self-contained page that replays ``commands`` (packed msgpack) in order, with an
    optional legend (see :func:`legend_html`); repeated meshes are written once (:func:`command_lines`)."""
    body = "".join(command_lines(commands))
    return _PAGE.format(title=html.escape(title), bundle=_bundle(), decoder=_DECODER, commands=body,
                        legend=legend_html(legend))


def command_bytes(packed_size: int) -> int:
    """Size in bytes that one packed command of ``packed_size`` bytes adds to the page."""
    return 4 * ((packed_size + 2) // 3) + len('fleetCommand("");\n')
