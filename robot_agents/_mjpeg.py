"""An MJPEG camera stream over HTTP on the loopback interface (stdlib http.server, a thread).

For each named source ``name`` the server answers

* ``GET /<name>.mjpg``: ``multipart/x-mixed-replace`` JPEG frames at ``fps``, which
  ``cv2.VideoCapture("http://127.0.0.1:<port>/<name>.mjpg")`` opens like a camera;
* ``GET /<name>.jpg``: one frame;

plus any extra documents given (``GET /<path>``), and ``GET /`` lists what is served. Each
stream connection renders its own frames, so a frame is always of the moment it is sent.
"""

from __future__ import annotations

import http.server
import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import cv2
import numpy as np

from ._errors import RobotIOError

__all__ = ["LOOPBACK", "MjpegServer"]

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
BOUNDARY = "frame"

FrameSource = Callable[[], np.ndarray]
Document = Callable[[], tuple[str, bytes]]


class MjpegServer:
    """Serves camera frames as MJPEG streams and snapshots on 127.0.0.1."""

    def __init__(self, streams: Mapping[str, FrameSource], *, port: int = 0, fps: float = 15.0,
                 quality: int = 90, documents: Mapping[str, Document] | None = None) -> None:
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.streams = dict(streams)
        self.documents = dict(documents or {})
        self.fps = fps
        self.quality = quality
        self.frames_sent = 0
        """Frames sent over all streams."""
        self._closing = threading.Event()
        self._count_lock = threading.Lock()
        try:
            self._httpd = http.server.ThreadingHTTPServer((LOOPBACK, port), self._handler())
        except OSError as exc:
            raise RobotIOError(f"cannot serve the camera on {LOOPBACK}:{port}: {exc.strerror}; "
                               "choose another --camera-port (0 picks a free one)") from exc
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        """The TCP port served."""
        return int(self._httpd.server_address[1])

    def url(self, name: str, kind: str = "mjpg") -> str:
        """URL of stream ``name`` (``kind`` "mjpg") or its snapshot ("jpg")."""
        return f"http://{LOOPBACK}:{self.port}/{name}.{kind}"

    def start(self) -> MjpegServer:
        """Serve on a daemon thread."""
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="mjpeg",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and end open streams."""
        self._closing.set()
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5)
        self._httpd.server_close()

    def __enter__(self) -> MjpegServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def encode(self, frame: np.ndarray) -> bytes:
        """One frame as JPEG bytes."""
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise RobotIOError("JPEG encoding of a camera frame failed")
        return bytes(data.tobytes())

    def _count(self) -> None:
        with self._count_lock:
            self.frames_sent += 1

    def _handler(self) -> type[http.server.BaseHTTPRequestHandler]:
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                path = self.path.split("?", 1)[0].lstrip("/")
                name, _, kind = path.rpartition(".")
                if kind == "mjpg" and name in server.streams:
                    server._stream(self, server.streams[name])
                elif kind == "jpg" and name in server.streams:
                    server._snapshot(self, server.streams[name])
                elif path in server.documents:
                    content_type, body = server.documents[path]()
                    self._send(200, content_type, body)
                elif path == "":
                    self._send(200, "text/plain; charset=utf-8", server._index().encode())
                else:
                    self._send(404, "text/plain; charset=utf-8",
                               f"no such path; served:\n{server._index()}".encode())

            def _send(self, status: int, content_type: str, body: bytes) -> None:
                self.send_response(status)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: Any) -> None:
                log.debug("mjpeg %s: " + format, self.address_string(), *args)

        return Handler

    def _index(self) -> str:
        lines = [f"/{n}.mjpg  /{n}.jpg" for n in self.streams]
        lines += [f"/{d}" for d in self.documents]
        return "\n".join(lines) + "\n"

    def _snapshot(self, handler: http.server.BaseHTTPRequestHandler, source: FrameSource) -> None:
        body = self.encode(source())
        handler.send_response(200)
        handler.send_header("Content-Type", "image/jpeg")
        handler.send_header("Content-Length", str(len(body)))
        handler.end_headers()
        handler.wfile.write(body)
        self._count()

    def _stream(self, handler: http.server.BaseHTTPRequestHandler, source: FrameSource) -> None:
        handler.send_response(200)
        handler.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        handler.send_header("Cache-Control", "no-cache, no-store")
        handler.send_header("Connection", "close")
        handler.end_headers()
        period = 1.0 / self.fps
        due = time.monotonic()
        try:
            while not self._closing.is_set():
                body = self.encode(source())
                handler.wfile.write(
                    f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(body)}"
                    "\r\n\r\n".encode() + body + b"\r\n")
                handler.wfile.flush()
                self._count()
                due = max(due + period, time.monotonic())
                self._closing.wait(max(0.0, due - time.monotonic()))
        except (BrokenPipeError, ConnectionResetError):
            log.debug("mjpeg: a viewer disconnected")
