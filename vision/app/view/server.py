"""The server of ``fidtrack live --serve [HOST:]PORT``: a read-only page of the run, while it runs.

The loop hands the server each frame with :meth:`LiveView.publish`, which only swaps references (the
latest item, and the item appended to a short ring of recent ones): no lock, no copy, no encoding. Everything
else happens in the server's threads, and only when a viewer asks: the record of a frame is written from
its :class:`fidtrack.vision.results.FrameResult` (:meth:`~fidtrack.vision.results.FrameResult.to_record`,
the JSON line's dict), the overlay drawn (:func:`fidtrack.vision.app.annotate.annotate_result`, the one of
``--record``) and JPEG-encoded once per frame a viewer takes. Frames a viewer cannot take are skipped and
counted; a viewer that stops reading blocks only its own connection (a send times out after
:data:`SEND_TIMEOUT_S`), never the loop.

Endpoints (docs/formats.md, "live view"): ``/`` the page (``index.html``, ``view.js``, ``view.css`` of this
package), ``/state`` the latest frame's record, ``/frame.jpg[?after=SEQ]`` the latest annotated frame (newer
than ``SEQ``: waits for it), ``/stream`` Server-Sent Events (``record`` per frame, ``run`` the counters,
``end`` the summary when the run stops), ``/info`` the camera, mount and run settings, ``/run`` the counters.
Nothing changes the run or reads a file the user names; the server stops with the run.
"""

from __future__ import annotations

import collections
import ipaddress
import json
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlparse

from fidtrack.vision.errors import UsageError

#: recent frames kept for the record stream (a viewer further behind skips records, counted)
RING = 64
#: a send to a viewer that does not read gives up after this (s): its connection is dropped
SEND_TIMEOUT_S = 5.0
#: how often a waiting request looks for a new frame (s); every wake-up takes the interpreter's lock from
#: the loop for a moment, so the server wakes rarely
POLL_S = 0.01
#: how often a stream sends what is new (s): the records of the frames since, in one write
STREAM_S = 0.05
#: how long ``/frame.jpg?after=SEQ`` waits for a newer frame before it answers with the latest (s)
FRAME_WAIT_S = 2.0
#: at the end, how long the server waits for open streams to send the ``end`` event (s)
END_WAIT_S = 2.0
JPEG_QUALITY = 80
#: the most frames per second the server draws and encodes (for all viewers together): a person watching
#: needs no more, and the loop's machine keeps its cores (bench/bench_live_view.py)
MAX_FRAME_RATE = 15.0
STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/view.js": ("view.js", "text/javascript; charset=utf-8"),
          "/view.css": ("view.css", "text/css; charset=utf-8")}
#: the page may load and fetch only from this server (the browser enforces it)
CSP = "default-src 'self'; img-src 'self' blob:; connect-src 'self'; base-uri 'none'; form-action 'none'"


def parse_address(text: str) -> tuple[str, int]:
    """``(host, port)`` of ``--serve [HOST:]PORT`` (host default ``127.0.0.1``; ``[::1]:PORT`` for IPv6).

    Raises
    ------
    UsageError
        A port that is not a number in 0..65535, or an empty host.
    """
    s = str(text).strip()
    host = "127.0.0.1"
    if s.startswith("["):
        host, sep, port = s[1:].partition("]:")
        if not sep:
            raise UsageError(f"--serve {text}: give [HOST]:PORT for an IPv6 host")
    elif ":" in s:
        host, _, port = s.rpartition(":")
    else:
        port = s
    if not host:
        raise UsageError(f"--serve {text}: empty host (give HOST:PORT or PORT)")
    try:
        p = int(port)
    except ValueError:
        raise UsageError(f"--serve {text}: the port must be a number (0: a free one)") from None
    if not 0 <= p <= 65535:
        raise UsageError(f"--serve {text}: the port must be in 0..65535")
    return host, p


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Server(ThreadingHTTPServer):
    daemon_threads = True  # a viewer's connection never keeps the process alive
    allow_reuse_address = False  # a port in use is refused, not shared

    def handle_error(self, request, client_address):
        """A viewer that went away (reset, timed out) is not the run's error: nothing on its stderr."""


class _Server6(_Server):
    address_family = socket.AF_INET6


class LiveView:
    """The live view's server: bound at construction, serving in a thread until :meth:`finish`.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: a free port, see :attr:`port`).
    registry : Registry
        The structures, for the overlay (the structure centre and axis length of each robot).
    info : dict
        What ``/info`` says (JSON-able): the camera, mount, filter, source.
    summarise : callable
        ``summarise(frames, frames_with_robot, unreadable_frames, counts, elapsed_s)`` -> the run's
        counters, the same dict the run returns at its end.

    Raises
    ------
    UsageError
        The port is in use, or the host is not a name or address of this machine.
    """

    def __init__(self, host: str, port: int, registry, info: dict, summarise):
        self.registry, self.info, self.summarise = registry, info, summarise
        cls = _Server6 if ":" in host else _Server
        try:
            self.httpd = cls((host, port), _handler(self))
        except socket.gaierror:
            raise UsageError(f"--serve {host}:{port}: no such host {host!r}") from None
        except OverflowError:
            raise UsageError(f"--serve {host}:{port}: the port must be in 0..65535") from None
        except OSError as e:
            import errno

            why = {errno.EADDRINUSE: "the port is in use (give another, or 0 for a free one)",
                   errno.EACCES: "no permission to listen there (ports below 1024 need privileges)",
                   errno.EADDRNOTAVAIL: "not an address of this machine"}.get(e.errno, e.strerror or str(e))
            raise UsageError(f"--serve {host}:{port}: {why}") from None
        self.host = host
        self.port = int(self.httpd.server_address[1])
        self.t_start = time.perf_counter()
        self._latest = None  # (seq, frame, result, t_read, record, n, seen, unreadable, counts, t)
        self._ring = collections.deque(maxlen=RING)
        self._summary = None  # set by finish(): the run's end
        self._lock = threading.Lock()  # the server's threads only, never the loop
        self._records = collections.OrderedDict()
        self._latest_image = None  # the latest item with an image (an unreadable frame has none)
        self._t_encoded = -1e9  # when the last frame was encoded (time.monotonic)
        self._jpeg = (None, b"", None)  # (seq, bytes, frame index) of the last encoded frame
        self.frames_shown = 0
        self.frames_skipped = 0
        self.records_skipped = 0
        self._streams = 0
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="fidtrack-live-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/"

    # --- the loop's side: reference swaps only --------------------------------------------------------------

    def publish(self, frame, result, t_read: float, record, n: int, seen: int, unreadable: int, counts) -> None:
        """Hand the server one frame (the loop's only call): ``frame`` (:class:`fidtrack.vision.app.sources.Frame`),
        its ``result`` (None for an unreadable frame), ``t_read`` (s), its ``record`` when the loop wrote
        it already (else None: written here on demand), the run's frame counters and ``counts`` so far."""
        item = (n, frame, result, t_read, record, n, seen, unreadable, counts, time.perf_counter())
        self._ring.append(item)
        if result is not None:
            self._latest_image = item
        self._latest = item

    def finish(self, summary: dict | None) -> None:
        """End the view with the run: open streams get the ``end`` event (``summary``, the run's counters),
        then the server stops (waiting at most :data:`END_WAIT_S` for the streams)."""
        self._summary = summary if summary is not None else {}
        t0 = time.monotonic()
        while self._streams > 0 and time.monotonic() - t0 < END_WAIT_S:
            time.sleep(POLL_S)
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=1.0)

    # --- the server's side ------------------------------------------------------------------------------------

    def record(self, item) -> dict:
        """The JSON line's record of a published item (written once, then cached)."""
        seq, fr, res, t_read, rec = item[:5]
        if rec is not None:
            return rec
        with self._lock:
            rec = self._records.get(seq)
            if rec is None:
                from fidtrack.vision.results import unreadable_record

                rec = (unreadable_record(fr.index, fr.t, fr.name, fr.error, t_read) if res is None
                       else res.to_record(fr.index, fr.name, t_read))
                self._records[seq] = rec
                while len(self._records) > 2 * RING:
                    self._records.popitem(last=False)
            return rec

    def run_counts(self, item=None) -> dict:
        """The run's counters at ``item`` (default the latest), with the view's own: frames shown and skipped."""
        item = item or self._latest
        if self._summary is not None:
            out = dict(self._summary)
        elif item is None:
            out = {}
        else:
            n, seen, unreadable, counts, t = item[5:10]
            out = self.summarise(n, seen, unreadable, counts, t - self.t_start)
        out["view"] = {"frames_shown": self.frames_shown, "frames_skipped": self.frames_skipped,
                       "records_skipped": self.records_skipped}
        out["ended"] = self._summary is not None
        return out

    def jpeg(self, after: int | None = None) -> tuple[bytes, int | None, int | None]:
        """``(JPEG, seq, frame index)`` of the latest annotated frame (one newer than ``after``, if one comes
        within :data:`FRAME_WAIT_S`); empty bytes before the first frame."""
        t0 = time.monotonic()
        if after is not None:
            rest = self._t_encoded + 1.0 / MAX_FRAME_RATE - t0  # at most MAX_FRAME_RATE frames a second
            if rest > 0:
                time.sleep(rest)
            while self._with_seq() <= after and self._summary is None and time.monotonic() - t0 < FRAME_WAIT_S:
                time.sleep(POLL_S)
        item = self._latest_image
        if item is None:
            return b"", None, None
        with self._lock:
            seq = item[0]
            if self._jpeg[0] != seq:
                import cv2

                from fidtrack.vision.app.annotate import annotate_result

                img = annotate_result(item[1].image, item[2], self.registry)
                ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                last = self._jpeg[0]
                if last is not None:
                    self.frames_skipped += max(0, self._images_between(last, seq))
                self.frames_shown += 1
                self._jpeg = (seq, buf.tobytes() if ok else b"", item[1].index)
                self._t_encoded = time.monotonic()
            return self._jpeg[1], self._jpeg[0], self._jpeg[2]

    def _with_seq(self) -> int:
        item = self._latest_image
        return -1 if item is None else item[0]

    def _images_between(self, a: int, b: int) -> int:
        """Frames with an image published after seq ``a`` and before ``b`` (the ones no viewer took)."""
        # unreadable frames carry no image, so they are not skipped images; the ring knows the recent ones
        ring = list(self._ring)
        known = {it[0]: it[2] is not None for it in ring}
        return sum(known.get(s, True) for s in range(a + 1, b))

    def stream(self, write) -> None:
        """Server-Sent Events to one viewer until the run ends: ``record`` (each new frame's record; a viewer
        more than :data:`RING` frames behind skips the older ones, counted), ``run`` (the counters), and at
        the end ``end`` (the run's summary)."""
        with self._lock:
            self._streams += 1
        try:
            write(b"retry: 1000\n\n")
            last = -1
            t_ping = time.monotonic()
            while True:
                ended = self._summary is not None
                ring = list(self._ring)
                new = [it for it in ring if it[0] > last]
                if new:
                    if last >= 0 and new[0][0] > last + 1:
                        self.records_skipped += new[0][0] - last - 1
                    parts = [b"event: record\nid: %d\ndata: %s\n\n" % (it[0], json.dumps(self.record(it)).encode())
                             for it in new]
                    parts.append(b"event: run\ndata: %s\n\n" % json.dumps(self.run_counts(new[-1])).encode())
                    write(b"".join(parts))
                    last = new[-1][0]
                    t_ping = time.monotonic()
                if ended:
                    write(b"event: end\ndata: %s\n\n" % json.dumps(self.run_counts()).encode())
                    return
                if time.monotonic() - t_ping > 10.0:
                    write(b": keep-alive\n\n")
                    t_ping = time.monotonic()
                time.sleep(STREAM_S)
        finally:
            with self._lock:
                self._streams -= 1


def _handler(view: LiveView):
    class Handler(BaseHTTPRequestHandler):
        server_version = "fidtrack-live"
        protocol_version = "HTTP/1.1"
        timeout = SEND_TIMEOUT_S  # a viewer that stops reading: its sends time out, its connection closes

        def log_message(self, format, *args):  # the run's stderr is for the run
            pass

        def _send(self, code: int, body: bytes, ctype: str, headers: dict | None = None) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("Content-Security-Policy", CSP)
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def _json(self, obj, code: int = 200) -> None:
            self._send(code, json.dumps(obj).encode(), "application/json")

        def do_HEAD(self):
            self.do_GET()

        def do_GET(self):
            u = urlparse(self.path)
            try:
                if u.path in STATIC:
                    name, ctype = STATIC[u.path]
                    self._send(200, resources.files(__package__).joinpath(name).read_bytes(), ctype)
                elif u.path == "/state":
                    item = view._latest
                    if item is None:
                        self._json({"error": "no frame yet"}, 503)
                    else:
                        self._json(view.record(item))
                elif u.path == "/frame.jpg":
                    q = parse_qs(u.query)
                    try:
                        after = int(q["after"][0]) if "after" in q else None
                    except ValueError:
                        after = None
                    body, seq, index = view.jpeg(after)
                    if not body:
                        self._json({"error": "no frame yet"}, 503)
                    else:
                        self._send(200, body, "image/jpeg",
                                   {"X-Fidtrack-Seq": str(seq), "X-Fidtrack-Frame": str(index)})
                elif u.path == "/info":
                    self._json(view.info)
                elif u.path == "/run":
                    self._json(view.run_counts())
                elif u.path == "/stream":
                    self.send_response(200)
                    self.send_header("Content-Type", "text/event-stream")
                    self.send_header("Cache-Control", "no-store")
                    self.send_header("Connection", "close")
                    self.end_headers()
                    self.close_connection = True

                    def write(b):
                        self.wfile.write(b)
                        self.wfile.flush()

                    view.stream(write)
                else:
                    self._json({"error": f"no such page {u.path!r}"}, 404)
            except (BrokenPipeError, ConnectionResetError, TimeoutError, socket.timeout):
                self.close_connection = True

    return Handler
