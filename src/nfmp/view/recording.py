"""The whole recording of a :class:`~nfmp.view.content.ViewContent` and where it goes: an ``.rrd`` file
(:func:`write_recording`), Rerun's web viewer, served from the files the ``rerun-sdk`` wheel ships with the
file beside it (:func:`serve_recording`), or the native viewer (:func:`spawn_viewer`)."""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote

from nfmp.errors import ConfigError
from nfmp.view import require_rerun
from nfmp.view.content import ViewContent
from nfmp.view.layout import UNTABBED, blueprint, untabbed_text
from nfmp.view.robot import RobotFigure
from nfmp.view.scenes import log_scene
from nfmp.view.training import log_training

APPLICATION = "nfmp"
DEFAULT_PORT = 9090


def check_output(path: Path, overwrite: bool) -> None:
    """Refuse an output that is not ``.rrd``, or that exists without ``overwrite``."""
    path = Path(path)
    if path.suffix.lower() != ".rrd":
        raise ConfigError(f"{path}: a recording is written as .rrd")
    if path.exists() and not overwrite:
        raise ConfigError(f"{path}: exists; pass --overwrite to replace it")
    if path.exists() and not path.is_file():
        raise ConfigError(f"{path}: exists and is not a file")


def write_recording(content: ViewContent, path: Path) -> Path:
    """Record ``content`` (every scene, the training, the blueprint) into the ``.rrd`` file ``path``."""
    rr = require_rerun()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION, recording_id=content.title)
    rec.save(path, default_blueprint=blueprint(content))
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    figure = RobotFigure(content.robot, content.joint_names) if content.robot is not None else None
    for record in content.scenes:
        log_scene(rec, content, record, figure)
    log_training(rec, content)
    listed = untabbed_text(content)
    if listed is not None:
        rec.log(UNTABBED, rr.TextDocument(listed, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.flush()
    rec.disconnect()
    return path


def check_port(port: int, host: str = "0.0.0.0") -> None:
    """Refuse a port another program listens on, before anything is recorded."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, port))
        except OSError as err:
            raise ConfigError(f"port {port} is in use (or not allowed: {err.strerror}); choose another with --port") from None


def serve_recording(path: Path, port: int = DEFAULT_PORT, seconds: float | None = None) -> None:
    """Serve the web viewer on ``port`` and the recording ``path`` beside it (over HTTP, on a free port: the
    viewer reads a whole file several times faster than a gRPC stream of it), print the address to open, and keep
    serving until interrupted (or for ``seconds``)."""
    rr = require_rerun()
    check_port(port)
    files = _file_server(Path(path))
    try:
        rr.serve_web_viewer(web_port=port, open_browser=False)
    except RuntimeError as err:
        files.shutdown()
        raise ConfigError(f"cannot serve on port {port} ({err}); choose another with --port") from None
    data_port = files.server_address[1]
    query = quote(f"http://localhost:{data_port}/{Path(path).name}", safe="")
    remote = quote(f"http://{socket.gethostname()}:{data_port}/{Path(path).name}", safe="")
    print(
        f"serving {path} (Ctrl-C to stop)\n  on this machine: http://localhost:{port}/?url={query}\n"
        f"  from elsewhere: http://{socket.gethostname()}:{port}/?url={remote} (or forward the ports {port} and {data_port})",
        flush=True,
    )
    started = time.monotonic()
    try:
        while seconds is None or time.monotonic() - started < seconds:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        files.shutdown()


def _file_server(path: Path) -> ThreadingHTTPServer:
    """An HTTP server on a free port, in a thread, that answers ``GET /<name of path>`` with the file (any origin
    may read it: the viewer's page is on another port) and nothing else."""

    class OneFile(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            if self.path.split("?")[0] != f"/{path.name}":
                self.send_error(404)
                return
            data = path.read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Access-Control-Allow-Origin", "*")
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args) -> None:
            pass

    server = ThreadingHTTPServer(("0.0.0.0", 0), OneFile)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def _stream_of(path: Path):
    """A recording stream of the same application and recording as the file ``path``, so that the viewer shows the
    file's content as one recording (not beside an empty one of the stream)."""
    from rerun.chunk import RrdReader

    rr = require_rerun()
    stored = RrdReader(path).recordings()
    if not stored:
        raise ConfigError(f"{path}: holds no recording")
    return rr.RecordingStream(stored[0].application_id, recording_id=stored[0].recording_id)


def check_display() -> None:
    """Refuse to open a window where there is no display (Linux without an X or Wayland display; assumed elsewhere)."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError(
            "--spawn opens a window, and there is no display here (DISPLAY and WAYLAND_DISPLAY are unset); use --serve and "
            "open the address in a browser, or --save and copy the file"
        )


def spawn_viewer(path: Path) -> None:
    """Open the recording ``path`` in Rerun's native viewer; :class:`ConfigError` where there is no display."""
    check_display()
    rec = _stream_of(path)
    rec.spawn()
    rec.log_file_from_path(path)
    rec.flush()
