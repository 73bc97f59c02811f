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
"""

from __future__ import annotations

import base64
import functools
import html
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
"""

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


def command_js(packed: bytes) -> str:
    """The page's JavaScript line replaying one packed command."""
    return f'fleetCommand("{base64.b64encode(packed).decode("ascii")}");\n'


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


def html_page(commands: list[bytes], title: str = "fleet replay", legend=()) -> str:
    """A self-contained page that replays ``commands`` (packed msgpack) in order, with an
    optional legend (see :func:`legend_html`)."""
    body = "".join(command_js(c) for c in commands)
    return _PAGE.format(title=html.escape(title), bundle=_bundle(), decoder=_DECODER, commands=body,
                        legend=legend_html(legend))


def page_overhead(title: str = "fleet replay", legend=()) -> int:
    """Size in bytes of :func:`html_page` with no command."""
    return len(html_page([], title, legend).encode("utf-8"))


def command_bytes(packed_size: int) -> int:
    """Size in bytes that one packed command of ``packed_size`` bytes adds to the page."""
    return 4 * ((packed_size + 2) // 3) + len('fleetCommand("");\n')
