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

The same server shows ``fidtrack formation --serve`` (:class:`FormationView`: the top view of every robot,
per follower its estimates and counters; ``/state`` the latest ``steps.jsonl`` line) and ``fidtrack slam
--serve`` (:class:`SlamView`: the map growing from each scan's points at its pose, the trajectory, the loop
closures as they are accepted; ``/state`` the latest scan's record, ``/stream`` also ``scan`` and ``closure``
events). :class:`View` holds what they share (the sockets, the ring, the stream, the end); each kind says
what its record, counters and extra events are, and ``/info``'s ``kind`` tells the page what to draw. Where
there is no camera image ``/frame.jpg`` answers 404 with the reason in one line.
"""

from __future__ import annotations

import collections
import ipaddress
import json
import math
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlparse

import numpy as np

from fidtrack.vision.errors import UsageError
# the formation's counters: the outcomes that took a measurement, and the fraction hidden that counts as wholly
# hidden, the summary's own (imported, so the view's counts cannot drift from summarise's)
from fidtrack.vision.formation.simulate import TAKEN, WHOLLY

#: recent frames kept for the record stream (a viewer further behind skips records, counted)
RING = 64
#: a send to a viewer that does not read gives up after this (s): its connection is dropped
SEND_TIMEOUT_S = 5.0
#: how often the end looks for open streams to have sent ``end`` (s)
POLL_S = 0.01
#: how often a stream sends what is new (s): the records of the frames since, in one write. Every wake-up
#: of a server thread takes the interpreter's lock from the loop for a moment (and, on a busy machine, may
#: leave the loop waiting for a core to get it back), so the server wakes rarely: a stream 10 times a
#: second, a frame request :data:`MAX_FRAME_RATE` times, the listening socket twice (bench/bench_live_view.py)
STREAM_S = 0.1
#: how often the listening thread looks whether the server is to stop (s)
LISTEN_POLL_S = 0.5
#: how long ``/frame.jpg?after=SEQ`` waits for a newer frame before it answers with the latest (s)
FRAME_WAIT_S = 2.0
#: at the end, how long the server waits for open streams to send the ``end`` event (s)
END_WAIT_S = 2.0
JPEG_QUALITY = 80
#: the most frames per second the server draws and encodes (for all viewers together): a person watching
#: needs no more, and the loop's machine keeps its cores (bench/bench_live_view.py)
MAX_FRAME_RATE = 15.0
#: how often a waiting ``/frame.jpg?after=SEQ`` looks for a newer frame (s): at the rate frames are drawn
FRAME_POLL_S = 1.0 / MAX_FRAME_RATE
#: the most records per second a stream of ``live --serve`` sends (:attr:`View.max_record_rate`): each record
#: written and encoded in the server's thread holds the interpreter's lock (~0.15 ms), so a loop at 250 fps
#: would lose ~4 % to a viewer that took every one; the newest is always sent
MAX_RECORD_RATE = 30.0
STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/view.js": ("view.js", "text/javascript; charset=utf-8"),
          "/view.css": ("view.css", "text/css; charset=utf-8"),
          "/formation.js": ("formation.js", "text/javascript; charset=utf-8"),
          "/slam.js": ("slam.js", "text/javascript; charset=utf-8")}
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


def announce(view, command: str, say) -> None:
    """Say where ``view`` listens (``say``: one line each), with a warning for a host off this machine."""
    if not is_loopback(view.host):
        say(f"{command}: warning: the live view listens on {view.host}: anyone on that network can watch the run "
            "(read-only); give --serve 127.0.0.1:PORT to keep it on this machine")
    say(f"{command}: the live view is at {view.url} (read-only; it stops with the run)")


def add_serve_arguments(p, what: str) -> None:
    """``--serve [HOST:]PORT`` and ``--pace [SPEED]`` of a command whose run ``what`` is watched."""
    p.add_argument("--serve", default=None, metavar="[HOST:]PORT",
                   help=f"serve a read-only live view of the run ({what}) at http://HOST:PORT/ (HOST default "
                        "127.0.0.1; PORT 0: a free one, printed); it stops with the run")
    p.add_argument("--pace", type=float, nargs="?", const=1.0, default=None, metavar="SPEED",
                   help="with --serve: hold the run to SPEED times its own clock (default 1 when given; without "
                        "--pace: as fast as it goes), to watch it; it changes no result but the wall times. "
                        "Without --serve it is refused (exit 2): the run writes its files at the end, so nothing "
                        "would see the pace")


def check_pace(pace, serve=None, command: str | None = None) -> None:
    """Refuse a ``--pace`` that is not > 0, and (given ``command``, a formation or slam run) one without
    ``--serve`` (``serve`` None): only the view sees the pace there (UsageError, exit 2)."""
    if pace is not None and not pace > 0:
        raise UsageError("--pace must be > 0")
    if pace is not None and command is not None and serve is None:
        raise UsageError(f"--pace holds {command}'s run to a speed to watch it in the live view: give --serve "
                         "[HOST:]PORT with it (without a view the run writes its files at the end, so nothing "
                         "would see the pace)")


class _Server(ThreadingHTTPServer):
    daemon_threads = True  # a viewer's connection never keeps the process alive
    allow_reuse_address = False  # a port in use is refused, not shared

    def handle_error(self, request, client_address):
        """A viewer that went away (reset, timed out) is not the run's error: nothing on its stderr; anything
        else is the view's own fault, said in one line (the run goes on)."""
        import sys

        e = sys.exc_info()[1]
        if not isinstance(e, (ConnectionError, TimeoutError, socket.timeout)):
            print(f"fidtrack: live view: a request failed: {type(e).__name__}: {e}", file=sys.stderr)


class _Server6(_Server):
    address_family = socket.AF_INET6


class View:
    """What every view's server shares: bound at construction, serving in a thread until :meth:`finish`.

    A kind (:class:`LiveView`, :class:`FormationView`, :class:`SlamView`) says what one published item's
    record is (:meth:`record`, ``/state``), the run's counters at an item (:meth:`counts_at`), the stream's
    extra events per item (:meth:`events`) and whether there is a frame to show (:meth:`jpeg`).

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: a free port, see :attr:`port`).
    info : dict
        What ``/info`` says (JSON-able), beside ``kind``.
    pace : float, optional
        Play the run at ``pace`` times its own time (:meth:`_pace`, called by the kinds' ``publish``): a
        replay slowed down, or a synthetic run held to its clock, for a viewer; None: as fast as it goes.

    Raises
    ------
    UsageError
        The port is in use, or the host is not a name or address of this machine.
    """

    kind = "view"
    #: recent items kept for the stream (a viewer further behind skips records, counted)
    ring_size = RING
    #: why ``/frame.jpg`` has nothing (404), for a kind with no camera image; None: it has frames
    no_frame = None
    #: the most records a second a stream sends (the newest of each send and others evenly between, the rest
    #: skipped and counted in ``records_skipped``); None: every record (the SLAM map needs each scan's points)
    max_record_rate = None

    def __init__(self, host: str, port: int, info: dict, pace: float | None = None):
        self.info = {"kind": self.kind, **info}
        self.pace = pace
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
        self._latest = None  # the latest published item (a tuple whose first entry is its sequence number)
        self._ring = collections.deque(maxlen=self.ring_size)
        self._summary = None  # set by finish(): the run's end
        self._lock = threading.Lock()  # the server's threads only, never the loop
        self._records = collections.OrderedDict()
        self._paced = None  # (key, wall time, run time) of the first item paced since the key changed
        self.records_skipped = 0
        self._streams = 0
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": LISTEN_POLL_S},
                                        name=f"fidtrack-{self.kind}-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/"

    def _pace(self, t: float, key=None) -> None:
        """With :attr:`pace`: sleep until run time ``t`` (s) is due, ``pace`` times faster than the clock,
        counted from the first item of ``key`` (a formation's mode restarts at t = 0)."""
        if not self.pace:
            return
        now = time.perf_counter()
        if self._paced is None or self._paced[0] != key:
            self._paced = (key, now, t)
        wait = self._paced[1] + (t - self._paced[2]) / self.pace - now
        if wait > 0:
            time.sleep(wait)

    def _put(self, item) -> None:
        """The loop's side: the item appended to the ring and made the latest (reference swaps only)."""
        self._ring.append(item)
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

    # --- what a kind says ---------------------------------------------------------------------------------------

    def make_record(self, item) -> dict:
        """The record of an item (``/state``), when the loop did not write it already."""
        raise NotImplementedError

    def counts_at(self, item) -> dict:
        """The run's counters at ``item`` (the run still going)."""
        return {}

    def counts_end(self, summary: dict) -> dict:
        """The run's counters from its summary (the run ended)."""
        return dict(summary)

    def events(self, item) -> list[bytes]:
        """Extra stream events for ``item`` (besides its ``record``)."""
        return []

    def jpeg(self, after: int | None = None) -> tuple[bytes, int | None, int | None]:
        """``(JPEG, seq, frame index)`` of the latest frame to show; empty bytes when there is none."""
        return b"", None, None

    # --- the server's side ------------------------------------------------------------------------------------

    def record(self, item) -> dict:
        """The record of a published item (``item[4]`` when the loop wrote it, else written once and cached)."""
        rec = item[4] if len(item) > 4 else None
        if rec is not None:
            return rec
        with self._lock:
            seq = item[0]
            rec = self._records.get(seq)
            if rec is None:
                rec = self.make_record(item)
                self._records[seq] = rec
                while len(self._records) > 2 * self.ring_size:
                    self._records.popitem(last=False)
            return rec

    def run_counts(self, item=None) -> dict:
        """The run's counters at ``item`` (default the latest; the summary's once the run ended), with the
        view's own (frames shown and skipped, records skipped) and ``ended``."""
        item = item or self._latest
        if self._summary is not None:
            out = self.counts_end(self._summary)
        elif item is None:
            out = {}
        else:
            out = self.counts_at(item)
        out["view"] = self._view_counts()
        out["ended"] = self._summary is not None
        return out

    def _view_counts(self) -> dict:
        return {"records_skipped": self.records_skipped}

    def stream(self, write) -> None:
        """Server-Sent Events to one viewer until the run ends: ``record`` (each new item's record; a viewer
        more than :attr:`ring_size` items behind skips the older ones, counted), the kind's own events,
        ``run`` (the counters), and at the end ``end`` (the run's summary)."""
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
                    first = new[0][0]
                    if self.max_record_rate and len(new) > max(1, round(self.max_record_rate * STREAM_S)):
                        keep = np.linspace(0, len(new) - 1, max(1, round(self.max_record_rate * STREAM_S)))
                        new = [new[i] for i in np.unique(keep.round().astype(int))]
                    with self._lock:  # the records this viewer does not get: behind the ring, or thinned
                        self.records_skipped += (first - last - 1 if last >= 0 else 0) + \
                            (new[-1][0] - first + 1 - len(new))
                    parts = []
                    for it in new:
                        rec = json.dumps(self.record(it)).encode()
                        parts.append(b"event: record\nid: %d\ndata: %s\n\n" % (it[0], rec))
                        parts.extend(self.events(it))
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


def _event(name: str, obj) -> bytes:
    return b"event: %s\ndata: %s\n\n" % (name.encode(), json.dumps(obj).encode())


class LiveView(View):
    """The view of ``fidtrack live --serve``: the latest annotated frame, the JSON line's record, the counters.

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

    kind = "live"
    #: a viewer's plots need no more; a camera at 30 fps has every record streamed
    max_record_rate = MAX_RECORD_RATE

    def __init__(self, host: str, port: int, registry, info: dict, summarise):
        self.registry, self.summarise = registry, summarise
        self._latest_image = None  # the latest item with an image (an unreadable frame has none)
        self._t_encoded = -1e9  # when the last frame was encoded (time.monotonic)
        self._jpeg = (None, b"", None)  # (seq, bytes, frame index) of the last encoded frame
        self.frames_shown = 0
        self.frames_skipped = 0
        self.frames_unencodable = 0  # frames cv2.imencode refused: /frame.jpg answered 500 with the reason
        super().__init__(host, port, info)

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

    # --- the server's side ------------------------------------------------------------------------------------

    def make_record(self, item) -> dict:
        from fidtrack.vision.results import unreadable_record

        seq, fr, res, t_read = item[:4]
        return (unreadable_record(fr.index, fr.t, fr.name, fr.error, t_read) if res is None
                else res.to_record(fr.index, fr.name, t_read))

    def counts_at(self, item) -> dict:
        n, seen, unreadable, counts, t = item[5:10]
        return self.summarise(n, seen, unreadable, counts, t - self.t_start)

    def _view_counts(self) -> dict:
        return {"frames_shown": self.frames_shown, "frames_skipped": self.frames_skipped,
                "frames_unencodable": self.frames_unencodable, "records_skipped": self.records_skipped}

    def jpeg(self, after: int | None = None) -> tuple[bytes, int | None, int | None]:
        """``(JPEG, seq, frame index)`` of the latest annotated frame (one newer than ``after``, if one comes
        within :data:`FRAME_WAIT_S`); empty bytes before the first frame."""
        t0 = time.monotonic()
        if after is not None:
            rest = self._t_encoded + 1.0 / MAX_FRAME_RATE - t0  # at most MAX_FRAME_RATE frames a second
            if rest > 0:
                time.sleep(rest)
            while self._with_seq() <= after and self._summary is None and time.monotonic() - t0 < FRAME_WAIT_S:
                time.sleep(FRAME_POLL_S)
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
                if ok:
                    self.frames_shown += 1
                else:  # answered 500 with the reason (the handler), counted once per frame
                    self.frames_unencodable += 1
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




class FormationView(View):
    """The view of ``fidtrack formation --serve``: every step's row (``/state``: the ``steps.jsonl`` line,
    ``{"mode": MODE, **row}``), the counters per mode and follower, no camera image.

    Parameters
    ----------
    host, port, info, pace
        As :class:`View`; ``info`` carries the formation (``graph``, ``radius_m``, ``rate_hz``, ``modes``).

    The counters while the run goes (:meth:`counts_at`), per mode: ``steps``, ``t``, and per follower its
    ``status`` now, ``status_frames``, ``occlusions`` (runs of steps with part of a leader hidden, summed over
    its leaders), ``wholly_hidden`` (runs with a leader wholly hidden), ``longest_gap_s`` (the longest run of
    steps without a measurement taken, s), ``stops`` and ``events``: counted as the mode's summary counts
    them (:func:`fidtrack.vision.formation.simulate.summarise`), over the steps so far; once the run ended,
    the summary's own (:meth:`counts_end`).
    """

    kind = "formation"
    ring_size = 256
    no_frame = ("a formation run has no single camera image to show: the page draws the top view from "
                "/stream's records")

    def __init__(self, host: str, port: int, info: dict, pace: float | None = None):
        self._rows = []  # (mode, row, wall time) of every step so far, appended by the loop
        self._tally = {}  # mode -> counters, over self._rows[:self._tallied]
        self._tallied = 0
        super().__init__(host, port, info, pace)

    def publish(self, mode: str, row: dict) -> None:
        """The observer of :func:`fidtrack.vision.app.formation_run.run_formation`: one step of ``mode``
        (its row, as :func:`fidtrack.vision.formation.simulate.simulate_formation` keeps it; not modified)."""
        self._pace(row["t"], mode)
        self._rows.append((mode, row, time.perf_counter()))
        self._put((len(self._rows), mode, row))

    def make_record(self, item) -> dict:
        return {"mode": item[1], **item[2]}

    def _count(self, upto: int) -> None:
        dt = 1.0 / float(self.info.get("rate_hz", 1.0))
        for mode, row, wall in self._rows[self._tallied:upto]:
            m = self._tally.setdefault(mode, {"steps": 0, "t": 0.0, "followers": {}, "_t0": wall})
            m["steps"] += 1
            m["t"] = row["t"]
            m["_t1"] = wall
            for rid, f in row["followers"].items():
                c = m["followers"].get(rid)
                if c is None:
                    c = m["followers"][rid] = {"status": None, "status_frames": {"tracking": 0, "predicting": 0,
                                                                                  "stopped": 0},
                                               "occlusions": 0, "wholly_hidden": 0, "longest_gap_s": 0.0,
                                               "stops": 0, "events": 0, "_hid": {}, "_whole": {}, "_gap": {}}
                c["status"] = f["status"]
                c["status_frames"][f["status"]] = c["status_frames"].get(f["status"], 0) + 1
                c["events"] += len(f["events"])
                c["stops"] += sum(e.startswith("stopping") for e in f["events"])
                for lead, s in f["sight"].items():
                    hid, whole = s["hidden"] > 0, s["hidden"] >= WHOLLY
                    c["occlusions"] += hid and not c["_hid"].get(lead, False)
                    c["wholly_hidden"] += whole and not c["_whole"].get(lead, False)
                    c["_hid"][lead], c["_whole"][lead] = hid, whole
                    gap = 0 if f["outcome"][lead] in TAKEN else c["_gap"].get(lead, 0) + 1
                    c["_gap"][lead] = gap
                    c["longest_gap_s"] = max(c["longest_gap_s"], gap * dt)
        self._tallied = max(self._tallied, upto)

    def counts_at(self, item) -> dict:
        with self._lock:
            self._count(item[0])
            modes = {}
            for mode, m in self._tally.items():
                wall = max(m.get("_t1", 0.0) - m["_t0"], 1e-9)
                modes[mode] = {"steps": m["steps"], "t": m["t"], "steps_per_s": (m["steps"] - 1) / wall
                               if m["steps"] > 1 else None,
                               "followers": {rid: {k: (dict(v) if isinstance(v, dict) else v) for k, v in c.items()
                                                   if not k.startswith("_")}
                                             for rid, c in m["followers"].items()}}
        return {"mode": item[1], "modes": modes}

    def counts_end(self, summary: dict) -> dict:
        """The counters of the run's ``summary.json``: per mode its steps and, per follower, the summary's
        status frames, occlusions, wholly hidden, longest gap, stops and events."""
        modes = {}
        for mode, s in (summary.get("modes") or {}).items():
            tm = (summary.get("timings") or {}).get(mode, {})
            fol = {}
            for rid, f in s["followers"].items():
                fol[rid] = {"status": None, "status_frames": f["status_frames"], "occlusions": f["occlusions"],
                            "wholly_hidden": f["wholly_hidden"], "longest_gap_s": f["longest_gap_s"],
                            "stops": len(f["stops"]), "events": f["events"],
                            "separation_rmse_m": f.get("separation_rmse_m")}
            modes[mode] = {"steps": tm.get("steps"), "t": summary.get("duration_s"),
                           "steps_per_s": tm["steps"] / tm["wall_s"] if tm.get("wall_s") else None,
                           "followers": fol}
        return {"mode": None, "modes": modes}


#: the most points of one scan the SLAM view sends (evenly thinned): the map drawn, not measured
SCAN_POINTS = 90


class SlamView(View):
    """The view of ``fidtrack slam --serve``: the scan's record (``/state``), its points at its pose and the
    loop closures as they are tried (``scan`` and ``closure`` events), the counters; no camera image.

    The record of a scan: the line ``scans.jsonl`` gets for it. With the line-feature front end that is the
    very line (the loop writes it as it goes); with the scan front end ``scans.jsonl`` is written at the end
    with the optimised poses and their covariances, so the live record has its keys but ``cov``, and ``pose``
    is the front end's (``trajectory_frontend.tum``'s) at that scan.
    """

    kind = "slam"
    ring_size = 1024
    no_frame = "a SLAM run has no camera image: the page draws the map from /stream's scan events"

    def __init__(self, host: str, port: int, info: dict, pace: float | None = None):
        self._poses = []  # every scan's front-end pose so far (the loop appends)
        self._n_closures = 0  # closures tried before the latest scan
        super().__init__(host, port, info, pace)

    def publish(self, scan, step, seconds: float, counts: dict, closures=None, record: dict | None = None) -> None:
        """The observer of :func:`fidtrack.vision.app.slam_run.run_log`: one ``scan`` done; ``step`` its
        front end's outcome (a :class:`fidtrack.vision.slam.mapper.StepInfo` or the line loop's step, with
        ``pose``), ``seconds`` its time, ``counts`` the front end's counters (copied here: the loop goes on
        changing them), ``closures`` the loop closures tried so far (a list the loop appends to), ``record``
        the scans.jsonl line when the loop wrote it."""
        self._pace(float(scan.time))
        snap = {k: (dict(v) if isinstance(v, dict) else v) for k, v in counts.items()}
        self._poses.append(np.asarray(step.pose, float))
        n0, n = self._n_closures, (0 if closures is None else len(closures))
        self._n_closures = n
        self._put((len(self._poses), scan, step, seconds, record, snap, closures, n0, n, time.perf_counter()))

    def make_record(self, item) -> dict:
        _, sc, st, dt = item[:4]
        return {"k": st.k, "time": st.time, "line_no": sc.line_no, "pose": [float(v) for v in st.pose],
                "source": st.source, "reason": st.reason, "inliers": round(st.inliers, 4),
                "score": round(st.score, 4), "window_m": round(st.window[0], 3),
                "window_deg": round(math.degrees(st.window[1]), 2), "seconds": round(dt, 6)}

    def events(self, item) -> list[bytes]:
        seq, sc, st = item[:3]
        x, y, th = (float(v) for v in st.pose)
        ok = np.isfinite(sc.ranges)
        if ok.any():
            P = sc.points()
            if len(P) > SCAN_POINTS:
                P = P[np.linspace(0, len(P) - 1, SCAN_POINTS).round().astype(int)]
            c, s = math.cos(th), math.sin(th)
            W = np.column_stack([x + c * P[:, 0] - s * P[:, 1], y + s * P[:, 0] + c * P[:, 1]]).round(3)
        else:
            W = np.zeros((0, 2))
        out = [_event("scan", {"k": seq - 1, "pose": [round(x, 4), round(y, 4), round(th, 5)],
                               "points": W.ravel().tolist()})]
        closures, a, n = item[6:9]
        if closures is not None:
            for c in closures[a:n]:  # the closures tried at this scan
                pi, pj = self._poses[c.i], self._poses[c.j]
                out.append(_event("closure", {"i": c.i, "j": c.j, "accepted": c.accepted, "partial": c.partial,
                                              "reason": c.reason, "pi": [round(float(v), 4) for v in pi[:2]],
                                              "pj": [round(float(v), 4) for v in pj[:2]]}))
        return out

    def counts_at(self, item) -> dict:
        seq, t = item[0], item[9]
        c = item[5]
        return {"scans": seq, "counts": c, "closures": _closure_counts(c), "elapsed_s": t - self.t_start,
                "scans_per_s": seq / max(t - self.t_start, 1e-9)}

    def counts_end(self, summary: dict) -> dict:
        """The counters of the run's ``summary.json``: its scans, the front end's counts and the closures."""
        c = summary.get("counts") or {}
        cl = summary.get("closures")
        if cl is None:  # the line loop: its back end's closures, found after the loop
            g = summary.get("graph") or {}
            cl = {"candidates": None, "accepted": g.get("loops"), "partial": None, "rejected": {}}
        return {"scans": summary.get("scans"), "counts": c, "closures": cl,
                "scans_per_s": summary.get("scans_per_second"), "map_lines": summary.get("map_lines")}


def _closure_counts(c: dict) -> dict:
    """The loop closures of the scan front end's counters (``loop_*``), as the summary's ``closures``."""
    if "loop_candidates" not in c:
        return {"candidates": None, "accepted": None, "partial": None, "rejected": {}}
    return {"candidates": c["loop_candidates"], "accepted": c["loop_accepted"], "partial": c["loop_partial"],
            "rejected": dict(c["loop_rejected"])}


def _handler(view: View):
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
                elif u.path == "/frame.jpg" and view.no_frame:
                    self._json({"error": view.no_frame}, 404)
                elif u.path == "/frame.jpg":
                    q = parse_qs(u.query, keep_blank_values=True)
                    try:
                        after = int(q["after"][0]) if "after" in q else None
                    except ValueError:
                        self._json({"error": "?after= must be a frame's sequence number (an integer, its "
                                             f"X-Fidtrack-Seq), got {q['after'][0]!r}"}, 400)
                        return
                    body, seq, index = view.jpeg(after)
                    if not body and seq is not None:
                        self._json({"error": f"frame {index} could not be encoded as a JPEG (cv2.imencode "
                                             "failed; counted in /run's view.frames_unencodable)"}, 500)
                    elif not body:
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
                    if self.command == "HEAD":  # the headers only
                        return

                    def write(b):
                        self.wfile.write(b)
                        self.wfile.flush()

                    view.stream(write)
                else:
                    self._json({"error": f"no such page {u.path!r}"}, 404)
            except (BrokenPipeError, ConnectionResetError, TimeoutError, socket.timeout):
                self.close_connection = True

    return Handler
