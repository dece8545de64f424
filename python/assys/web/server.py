"""The dashboard's HTTP server: the static page, the supervisor's snapshot as JSON, the camera
views as JPEG, and the operator's hold and reset requests.

Standard library only (:class:`http.server.ThreadingHTTPServer`): one thread per request, so a
slow or failing supervisor call answers that one request with an error and never stops the
server. The page can hold the robot, so access is guarded:

- loopback by default; binding any other address needs a token and refuses to start without one;
- with a token every request must carry it (``Authorization: Bearer``, ``X-Assys-Token``, the
  ``token`` query parameter or the ``assys_token`` cookie set when the page is opened with it);
  a missing token is 401, a wrong one 403, and neither ever reaches the supervisor;
- without a token the ``Host`` header must name the loopback (DNS rebinding), and a POST whose
  ``Origin`` is another site is refused (cross-site requests from other pages in the browser).

Endpoints
---------
``GET /``                 the page (``static/index.html``; ``/static/<file>`` for its assets)
``GET /api/config``       ``{"camera_names": [...], "refresh_ms": int, "version": str}``
``GET /api/state``        ``supervisor.snapshot()`` as JSON (non-finite numbers become null)
``GET /api/view/<i>.jpg`` ``supervisor.view_jpeg(i)``; 404 for an unknown camera, 503 without a frame
``GET /api/occupancy.png`` ``supervisor.occupancy_png()``: the occupied voxels from above and two sides
                          with the clusters' boxes; 503 before the first set, 404 if the supervisor has none
``GET /api/coverage.png`` ``supervisor.coverage_png()``: the coverage map of the guarded volume (where
                          fewer than two cameras see); 503 without an occupancy grid, 404 as above
``POST /api/hold``        ``supervisor.request_hold(reason)``; body optionally ``{"reason": str}``
``POST /api/reset``       ``supervisor.request_reset()``; 200 when accepted, 409 when refused

Errors are JSON ``{"error": str}``: 503 when the supervisor call failed, 500 when a hold or reset
request raised (the page shows that the hold did not go through).
"""

from __future__ import annotations

import hmac
import http.cookies
import ipaddress
import json
import logging
import math
import re
import secrets
import socket
import threading
import urllib.parse
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

__all__ = ["DashboardServer", "generate_token", "is_loopback_host"]

log = logging.getLogger("assys.web")

STATIC_DIR = Path(__file__).resolve().parent / "static"
_CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".png": "image/png",
    ".svg": "image/svg+xml",
}
_VIEW_PATH = re.compile(r"^/api/view/(\d{1,3})\.jpg$")
# Optional pictures: path -> the supervisor method that draws it (PNG bytes or None).
_PICTURES = {"/api/occupancy.png": "occupancy_png", "/api/coverage.png": "coverage_png"}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}
MIN_TOKEN_LENGTH = 16
MAX_BODY_BYTES = 4096
MAX_REASON_CHARS = 200
TOKEN_COOKIE = "assys_token"
# Page scripts and pictures come from this server only; no framing (a hold button inside
# someone else's page could be clicked by deception).
_SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' blob: data:; script-src 'self'; style-src 'self'; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
    ),
}


def generate_token() -> str:
    """A fresh random access token (URL-safe text, 32 characters)."""
    return secrets.token_urlsafe(24)


def is_loopback_host(host: str) -> bool:
    """True when ``host`` (an IP address or host name, IPv6 with or without brackets) is the loopback.

    Names other than ``localhost`` count as non-loopback: what they resolve to can change.
    """
    name = host.strip().strip("[]").lower()
    if name in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _jsonable(value, path: str = "snapshot"):
    """``value`` as plain JSON types: numpy arrays and scalars unpacked, NaN/inf as None.

    Raises
    ------
    TypeError
        For anything that has no JSON form, naming where it sits in the snapshot.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _jsonable(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{path}[{i}]") for i, v in enumerate(value)]
    tolist = getattr(value, "tolist", None)  # numpy arrays and numpy scalars, without importing numpy
    if callable(tolist):
        return _jsonable(tolist(), path)
    raise TypeError(f"{path} is a {type(value).__name__}, which has no JSON form")


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address, handler, dashboard: "DashboardServer", family: int):
        self.address_family = family
        self.dashboard = dashboard
        super().__init__(address, handler)

    def handle_error(self, request, client_address):  # keep serving; log instead of printing
        log.exception("dashboard: error while serving %s", client_address)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "assys-dashboard"
    sys_version = ""
    timeout = 10.0  # seconds a client may take to send its request; slow clients cannot pile up

    # ------------------------------------------------------------------ plumbing
    def log_message(self, fmt, *args):  # noqa: D401 - http.server hook
        log.debug("dashboard %s: " + fmt, self.client_address[0], *args)

    def _send(self, status: int, body: bytes, content_type: str, extra_headers: dict | None = None) -> None:
        try:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            for name, value in _SECURITY_HEADERS.items():
                self.send_header(name, value)
            for name, value in (extra_headers or {}).items():
                self.send_header(name, value)
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)
        except (BrokenPipeError, ConnectionResetError, socket.timeout):
            log.debug("dashboard: client %s went away", self.client_address[0])

    def _send_json(self, status: int, payload, extra_headers: dict | None = None) -> None:
        body = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        self._send(status, body, "application/json", extra_headers)

    def _error(self, status: int, message: str, extra_headers: dict | None = None) -> None:
        self._send_json(status, {"error": message, "status": int(status)}, extra_headers)

    # ------------------------------------------------------------------ access control
    def _presented_token(self, query: dict) -> str | None:
        auth = self.headers.get("Authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        if self.headers.get("X-Assys-Token"):
            return self.headers["X-Assys-Token"].strip()
        if "token" in query:
            return query["token"][0]
        cookie_header = self.headers.get("Cookie")
        if cookie_header:
            try:
                jar = http.cookies.SimpleCookie(cookie_header)
            except http.cookies.CookieError:
                return None
            if TOKEN_COOKIE in jar:
                return jar[TOKEN_COOKIE].value
        return None

    def _authorised(self, query: dict) -> bool:
        """Check token, Host and Origin; answer the request and return False when refused."""
        dashboard = self.server.dashboard
        if dashboard.token is not None:
            presented = self._presented_token(query)
            if presented is None:
                self._error(
                    HTTPStatus.UNAUTHORIZED,
                    "this dashboard needs its access token "
                    "(open the page as /?token=<token> or send 'Authorization: Bearer <token>')",
                    {"WWW-Authenticate": 'Bearer realm="assys"'},
                )
                return False
            if not hmac.compare_digest(presented.encode("utf-8", "replace"), dashboard.token.encode()):
                log.warning(
                    "dashboard: wrong token from %s for %s %s",
                    self.client_address[0],
                    self.command,
                    self.path.split("?")[0],
                )
                self._error(HTTPStatus.FORBIDDEN, "wrong access token")
                return False
        else:
            host = self.headers.get("Host", "")
            hostname = urllib.parse.urlsplit("//" + host).hostname or ""
            if not is_loopback_host(hostname):
                self._error(
                    HTTPStatus.FORBIDDEN, f"Host {host!r} is not the loopback; this dashboard runs without a token"
                )
                return False
        if self.command == "POST":
            origin = self.headers.get("Origin")
            if origin is not None:
                origin_host = urllib.parse.urlsplit(origin).netloc
                if origin_host.lower() != self.headers.get("Host", "").lower():
                    log.warning("dashboard: refused cross-site %s from origin %r", self.path, origin)
                    self._error(HTTPStatus.FORBIDDEN, f"cross-site request from {origin!r} refused")
                    return False
        return True

    # ------------------------------------------------------------------ dispatch
    def do_GET(self):  # noqa: N802 - http.server hook
        self._dispatch(self._get_routes)

    def do_HEAD(self):  # noqa: N802
        self._dispatch(self._get_routes)

    def do_POST(self):  # noqa: N802
        self._dispatch(self._post_routes)

    def _dispatch(self, routes) -> None:
        try:
            url = urllib.parse.urlsplit(self.path)
            query = urllib.parse.parse_qs(url.query, keep_blank_values=True)
            if not self._authorised(query):
                return
            routes(url.path, query)
        except Exception as exc:  # the server keeps serving whatever one request does
            log.exception("dashboard: %s %s failed", self.command, self.path)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {type(exc).__name__}: {exc}")

    def _get_routes(self, path: str, query: dict) -> None:
        dashboard = self.server.dashboard
        if path in ("/", "/index.html"):
            if dashboard.token is not None and "token" in query:
                # Keep the token in a cookie and out of the address bar and history.
                cookie = f"{TOKEN_COOKIE}={dashboard.token}; Path=/; HttpOnly; SameSite=Strict"
                self._send(HTTPStatus.SEE_OTHER, b"", "text/plain", {"Location": "/", "Set-Cookie": cookie})
                return
            self._static("index.html")
        elif path.startswith("/static/"):
            self._static(path[len("/static/") :])
        elif path == "/api/state":
            self._state()
        elif path == "/api/config":
            self._config()
        elif (match := _VIEW_PATH.match(path)) is not None:
            self._view(int(match.group(1)))
        elif path in _PICTURES:
            self._picture(_PICTURES[path])
        elif path in ("/api/hold", "/api/reset"):
            self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{path} needs POST", {"Allow": "POST"})
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such page: {path}")

    def _post_routes(self, path: str, query: dict) -> None:
        if path == "/api/hold":
            self._hold()
        elif path == "/api/reset":
            self._reset()
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such action: {path}")

    # ------------------------------------------------------------------ pages
    def _static(self, name: str) -> None:
        asset = self.server.dashboard.assets.get(name)  # a fixed set read at start: no path traversal
        if asset is None:
            self._error(HTTPStatus.NOT_FOUND, f"no such file: {name}")
            return
        body, content_type = asset
        self._send(HTTPStatus.OK, body, content_type)

    def _config(self) -> None:
        from .. import __version__

        dashboard = self.server.dashboard
        try:
            names = [str(n) for n in dashboard.supervisor.camera_names]
        except Exception as exc:
            log.warning("dashboard: camera_names failed: %s", exc)
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.camera_names failed: {type(exc).__name__}: {exc}")
            return
        self._send_json(
            HTTPStatus.OK, {"camera_names": names, "refresh_ms": dashboard.refresh_ms, "version": __version__}
        )

    def _state(self) -> None:
        dashboard = self.server.dashboard
        if not dashboard.call_slots.acquire(timeout=dashboard.call_timeout_s):
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "supervisor busy: earlier snapshot calls have not returned")
            return
        try:
            snapshot = dashboard.supervisor.snapshot()
        except Exception as exc:
            log.warning("dashboard: snapshot failed: %s: %s", type(exc).__name__, exc)
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.snapshot() failed: {type(exc).__name__}: {exc}")
            return
        finally:
            dashboard.call_slots.release()
        if not isinstance(snapshot, dict):
            self._error(
                HTTPStatus.SERVICE_UNAVAILABLE,
                f"supervisor.snapshot() returned a {type(snapshot).__name__}, not a dict",
            )
            return
        try:
            payload = _jsonable(snapshot)
        except (TypeError, RecursionError) as exc:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.snapshot() is not JSON: {exc}")
            return
        self._send_json(HTTPStatus.OK, payload)

    def _view(self, index: int) -> None:
        dashboard = self.server.dashboard
        try:
            n_cameras = len(dashboard.supervisor.camera_names)
        except Exception as exc:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.camera_names failed: {type(exc).__name__}: {exc}")
            return
        if index >= n_cameras:
            self._error(HTTPStatus.NOT_FOUND, f"no camera {index}: the cell has {n_cameras} (0..{n_cameras - 1})")
            return
        if not dashboard.call_slots.acquire(timeout=dashboard.call_timeout_s):
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "supervisor busy: earlier view calls have not returned")
            return
        try:
            jpeg = dashboard.supervisor.view_jpeg(index)
        except Exception as exc:
            log.warning("dashboard: view_jpeg(%d) failed: %s: %s", index, type(exc).__name__, exc)
            self._error(
                HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.view_jpeg({index}) failed: {type(exc).__name__}: {exc}"
            )
            return
        finally:
            dashboard.call_slots.release()
        if jpeg is None:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"no frame yet from camera {index}")
            return
        if not isinstance(jpeg, (bytes, bytearray, memoryview)) or bytes(jpeg[:2]) != b"\xff\xd8":
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.view_jpeg({index}) did not return JPEG bytes")
            return
        self._send(HTTPStatus.OK, bytes(jpeg), "image/jpeg")

    def _picture(self, method: str) -> None:
        dashboard = self.server.dashboard
        draw = getattr(dashboard.supervisor, method, None)
        if not callable(draw):
            self._error(HTTPStatus.NOT_FOUND, f"this supervisor has no {method}()")
            return
        if not dashboard.call_slots.acquire(timeout=dashboard.call_timeout_s):
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "supervisor busy: earlier calls have not returned")
            return
        try:
            png = draw()
        except Exception as exc:
            log.warning("dashboard: %s() failed: %s: %s", method, type(exc).__name__, exc)
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.{method}() failed: {type(exc).__name__}: {exc}")
            return
        finally:
            dashboard.call_slots.release()
        if png is None:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"no picture yet from supervisor.{method}()")
            return
        if not isinstance(png, (bytes, bytearray, memoryview)) or bytes(png[:8]) != _PNG_SIGNATURE:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"supervisor.{method}() did not return PNG bytes")
            return
        self._send(HTTPStatus.OK, bytes(png), "image/png")

    # ------------------------------------------------------------------ actions
    def _read_json_body(self) -> dict | None:
        """The request body as a JSON object ({} when empty); None after answering 400/413."""
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            self._error(HTTPStatus.BAD_REQUEST, "Content-Length is not a number")
            return None
        if length < 0 or length > MAX_BODY_BYTES:
            self._error(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"request body must be 0..{MAX_BODY_BYTES} bytes, got {length}"
            )
            return None
        raw = self.rfile.read(length) if length else b""
        if not raw.strip():
            return {}
        try:
            body = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            self._error(HTTPStatus.BAD_REQUEST, f"request body is not JSON: {exc}")
            return None
        if not isinstance(body, dict):
            self._error(HTTPStatus.BAD_REQUEST, f"request body must be a JSON object, got {type(body).__name__}")
            return None
        return body

    def _hold(self) -> None:
        body = self._read_json_body()
        if body is None:
            return
        reason = body.get("reason", "operator")
        if (
            not isinstance(reason, str)
            or not reason.strip()
            or len(reason) > MAX_REASON_CHARS
            or not reason.isprintable()
        ):
            self._error(HTTPStatus.BAD_REQUEST, f"reason must be printable text of 1..{MAX_REASON_CHARS} characters")
            return
        reason = reason.strip()
        log.warning("dashboard: hold requested by %s: %s", self.client_address[0], reason)
        try:
            self.server.dashboard.supervisor.request_hold(reason=reason)
        except Exception as exc:
            log.error("dashboard: request_hold failed: %s: %s", type(exc).__name__, exc)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"hold request failed: {type(exc).__name__}: {exc}")
            return
        self._send_json(HTTPStatus.OK, {"ok": True, "action": "hold", "reason": reason})

    def _reset(self) -> None:
        if self._read_json_body() is None:
            return
        log.warning("dashboard: reset requested by %s", self.client_address[0])
        try:
            accepted = self.server.dashboard.supervisor.request_reset()
        except Exception as exc:
            log.error("dashboard: request_reset failed: %s: %s", type(exc).__name__, exc)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"reset request failed: {type(exc).__name__}: {exc}")
            return
        if accepted is True:
            self._send_json(HTTPStatus.OK, {"ok": True, "action": "reset"})
        else:
            self._send_json(
                HTTPStatus.CONFLICT,
                {
                    "ok": False,
                    "action": "reset",
                    "error": "reset refused by the supervisor (the cause of the fault may persist)",
                },
            )


class DashboardServer:
    """Serve the live dashboard of one supervisor over HTTP.

    Parameters
    ----------
    supervisor : object
        Provides ``snapshot() -> dict``, ``view_jpeg(index) -> bytes | None``,
        ``request_hold(reason=...)``, ``request_reset() -> bool`` and ``camera_names``; optionally
        ``occupancy_png()`` and ``coverage_png()`` (PNG bytes or None) for the occupancy pictures.
    host : str
        Address to bind. Loopback (``127.0.0.1``, ``::1``, ``localhost``) by default; any other
        address needs ``token``.
    port : int
        TCP port; 0 picks a free one (see :attr:`url` after :meth:`start`).
    token : str, optional
        Access token of at least 16 characters (:func:`generate_token`); when set every request
        must carry it.
    refresh_ms : int
        How often the page polls the state, ms (50..5000).

    Raises
    ------
    ValueError
        A non-loopback ``host`` without a token, a short token, or a bad ``refresh_ms``.
    """

    def __init__(
        self, supervisor, host: str = "127.0.0.1", port: int = 0, token: str | None = None, *, refresh_ms: int = 200
    ):
        if token is not None:
            if (
                not isinstance(token, str)
                or len(token) < MIN_TOKEN_LENGTH
                or not token.isprintable()
                or token != token.strip()
            ):
                raise ValueError(
                    f"dashboard token must be printable text of at least {MIN_TOKEN_LENGTH} characters "
                    "without surrounding spaces (use assys.web.generate_token())"
                )
        if not is_loopback_host(host) and token is None:
            raise ValueError(
                f"refusing to serve the dashboard on {host!r} without a token: the page can hold and "
                "reset the robot; pass token=generate_token() or bind 127.0.0.1"
            )
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port must be 0..65535, got {port!r}")
        if not isinstance(refresh_ms, int) or not 50 <= refresh_ms <= 5000:
            raise ValueError(f"refresh_ms must be an int in 50..5000, got {refresh_ms!r}")
        for name in ("snapshot", "view_jpeg", "request_hold", "request_reset"):
            if not callable(getattr(supervisor, name, None)):
                raise ValueError(
                    f"supervisor has no callable {name}(); the dashboard needs snapshot, view_jpeg, "
                    "request_hold, request_reset and camera_names"
                )
        self.supervisor = supervisor
        self.host = host
        self.port = port
        self.token = token
        self.refresh_ms = refresh_ms
        self.assets = self._load_assets()
        # At most this many supervisor calls in flight: a stuck supervisor costs a few threads, not all.
        self.call_slots = threading.BoundedSemaphore(6)
        self.call_timeout_s = 2.0
        self._httpd: _Server | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @staticmethod
    def _load_assets() -> dict:
        if not (STATIC_DIR / "index.html").is_file():
            raise FileNotFoundError(f"dashboard page missing: {STATIC_DIR / 'index.html'} (broken installation)")
        assets = {}
        for path in sorted(STATIC_DIR.iterdir()):
            content_type = _CONTENT_TYPES.get(path.suffix)
            if path.is_file() and content_type is not None:
                assets[path.name] = (path.read_bytes(), content_type)
        return assets

    @property
    def url(self) -> str | None:
        """``http://host:port/`` once started (without the token), else None."""
        if self._httpd is None:
            return None
        host = self.host.strip("[]")
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{self._httpd.server_address[1]}/"

    @property
    def login_url(self) -> str | None:
        """:attr:`url` with ``?token=`` appended when a token is set: the address to open in a browser."""
        url = self.url
        if url is None or self.token is None:
            return url
        return f"{url}?token={urllib.parse.quote(self.token)}"

    def start(self) -> str:
        """Bind and serve in a background thread; return :attr:`url`.

        Raises
        ------
        OSError
            When the address cannot be bound (port in use, address not on this machine).
        RuntimeError
            When already started.
        """
        with self._lock:
            if self._httpd is not None:
                raise RuntimeError("dashboard already started")
            host = self.host.strip("[]")
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            self._httpd = _Server((host, self.port), _Handler, self, family)
            self._thread = threading.Thread(
                target=self._httpd.serve_forever, kwargs={"poll_interval": 0.1}, name="assys-dashboard", daemon=True
            )
            self._thread.start()
        log.info("dashboard serving at %s", self.url)
        return self.url

    def stop(self) -> None:
        """Stop serving and close the socket (safe to call twice or before :meth:`start`)."""
        with self._lock:
            httpd, thread = self._httpd, self._thread
            self._httpd = self._thread = None
        if httpd is not None:
            httpd.shutdown()
            httpd.server_close()
        if thread is not None:
            thread.join(timeout=5.0)

    def __enter__(self) -> "DashboardServer":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
