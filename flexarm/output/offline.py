"""meshcat without its server: its pieces imported lazily, and a window that records.

How the file stays self-contained: meshcat's ``static_html()`` normally asks meshcat's
ZMQ server for the scene, and meshcat 0.3.2's server binds its HTTP file server on *all*
network interfaces (``tornado`` ``listen(port)`` without an address: ``0.0.0.0:7000``
and ``[::]:7000``). flexarm starts no server: the
:class:`meshcat.Visualizer` is given an in-memory window (:class:`OfflineWindow`) that
records each command, msgpack-encoded as meshcat's client would send it to the server
(floats in single precision), and whose
``static_html()`` assembles the page the server would: meshcat's ``main.min.js`` inlined,
then the commands replayed. The commands are embedded as base64 and decoded with
``atob`` (the server's page fetches one ``data:`` URL per command instead). Opening the
file requests nothing but the file itself and two 5x5 GIFs written out as ``data:`` URLs
in the stylesheet of meshcat's control panel (dat.GUI). No process, no socket, nothing to
shut down.
"""

from __future__ import annotations

import base64
import html
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexarm.errors import ExportError, missing_dependency


@dataclass(frozen=True)
class Meshcat:
    """The lazily imported meshcat pieces."""

    meshcat: Any
    geometry: Any
    animation: Any
    umsgpack: Any
    pinocchio_visualizer: Any
    main_js: str


def import_meshcat(where: str) -> Meshcat:
    """meshcat's pieces and its viewer script, or an ExportError naming ``where``."""
    try:
        with warnings.catch_warnings():
            # meshcat 0.3.2 imports zmq.eventloop.ioloop, deprecated since pyzmq 17.
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
            import meshcat.animation
            import meshcat.geometry
            import umsgpack
            from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:
        raise ExportError(f"{where}: {missing_dependency('meshcat', exc)}") from exc
    js_path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    try:
        main_js = js_path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"{where}: meshcat's viewer script is missing: {exc}") from exc
    if "</script" in main_js.lower():
        raise ExportError(f"{where}: {js_path} cannot be inlined (it contains '</script')")
    return Meshcat(
        meshcat, meshcat.geometry, meshcat.animation, umsgpack, MeshcatVisualizer, main_js
    )


class OfflineWindow:
    """A meshcat window that records commands in memory instead of talking to a server.

    It stands in for :class:`meshcat.visualizer.ViewerWindow` (``meshcat.Visualizer``
    only calls ``send`` and ``get_scene``): ``send`` packs a command with msgpack, as the
    server would receive it (floats in single precision), and ``get_scene`` builds the
    page the server's ``static_html()`` would, with the commands replayed from base64
    instead of fetched from ``data:`` URLs, and ``overlay`` (HTML) appended to the body.
    """

    def __init__(self, umsgpack: Any, main_js: str) -> None:
        self._umsgpack = umsgpack
        self._main_js = main_js
        self.commands: list[bytes] = []
        self.overlay = ""
        self.title = "flexarm"

    def send(self, command: Any) -> None:
        """Record one command as meshcat's client would send it (msgpack, single floats)."""
        self.commands.append(
            self._umsgpack.packb(command.lower(), force_float_precision="single")
        )

    def get_scene(self) -> str:
        """The page: meshcat's viewer script inlined, then every command replayed."""
        blobs = ",\n".join(f'"{base64.b64encode(c).decode("ascii")}"' for c in self.commands)
        return _PAGE.format(
            title=html.escape(self.title),
            main_js=self._main_js,
            commands=blobs,
            overlay=self.overlay,
        )


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#flexarm-legend {{ position: absolute; left: 12px; top: 12px; max-width: 46em;
  padding: 8px 12px; background: rgba(255, 255, 255, 0.85); border-radius: 4px;
  font: 13px/1.45 sans-serif; color: #222; pointer-events: none; }}
#flexarm-legend .swatch {{ display: inline-block; width: 1.6em; height: 0.35em;
  vertical-align: middle; margin-right: 0.4em; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{main_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = [
{commands}
  ];
  for (var i = 0; i < commands.length; i++) {{
    var text = atob(commands[i]);
    var bytes = new Uint8Array(text.length);
    for (var k = 0; k < text.length; k++) {{ bytes[k] = text.charCodeAt(k); }}
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
{overlay}
</body>
</html>
"""
