"""The labelling web app: one page, a two-call JSON API and the clips, over a :class:`LabelStore`.

Standard library only (``http.server``). Every request (the page, the API, the clips) must carry a
labeller's token, as ``?token=...`` or as ``Authorization: Bearer ...``; anything else is answered 401.
The page and the API never show which run, env or algorithm a pair comes from: a pair is its random id
and two clip URLs, and a waiting run is its number, its newest session and its pending count.

Routes:
    ``GET /``: the labelling page (``static/index.html``).
    ``GET /api/next``: ``{"pair": {"id", "clips"} | null, "labeller", "answered", "waiting"}``; the pair is
    leased to the labeller (:meth:`LabelStore.next_pair`), null when none is free.
    ``POST /api/label``: body ``{"pair": ID, "label": "left" | "right" | "equal" | "skip"}``; 200
    ``{"stored": true}``, 409 when the pair was answered already, 400 for a malformed body, 404 for a
    pair this labeller cannot answer, 413 for a body over :data:`MAX_BODY_BYTES`.
    ``GET /clip/<pair id>/<0|1>``: the side's clip (``video/webm``, or ``image/webp`` in older labelling
    directories: the type follows the file's extension), found only through
    :meth:`LabelStore.clip_for` (the request path never becomes a file path).

Example:
    >>> import tempfile, threading, urllib.request, json
    >>> store = LabelStore(tempfile.mkdtemp())
    >>> token = store.add_labeller("alice")
    >>> server = make_server(store, port=0)  # an ephemeral port on 127.0.0.1
    >>> thread = threading.Thread(target=server.serve_forever, daemon=True)
    >>> thread.start()
    >>> url = "http://127.0.0.1:%d/api/next?token=%s" % (server.server_address[1], token)
    >>> json.load(urllib.request.urlopen(url))
    {'pair': None, 'labeller': 'alice', 'answered': 0, 'waiting': []}
    >>> server.shutdown(); server.server_close()

From a shell: ``pbrl-label serve --dir LABEL_DIR [--host 127.0.0.1] [--port 8765]``.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import sys
import traceback
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from pbrl_envs.human.encode import media_type
from pbrl_envs.human.store import LABEL_VALUES, LEASE_SECONDS, LabelStore

MAX_BODY_BYTES = 4096
"""The largest ``POST /api/label`` body accepted; a larger one is answered 413."""

_DRAIN_BYTES = 65536
"""A refused body up to this size is read and dropped first, so that the client sees the answer."""

CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'"
)
"""Only this origin plus the page's inline script and style (``data:`` images: the empty favicon)."""

SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Frame-Options": "DENY",
    "Cross-Origin-Resource-Policy": "same-origin",
    "Cache-Control": "no-store",
}
"""Sent with every response."""

_CLIP_PATH = re.compile(r"/clip/([0-9a-f]{32})/([01])")
_CONTENT_LENGTH = re.compile(r"[0-9]{1,12}")
_ALLOWED_METHODS = "GET, POST"
_UNAUTHORIZED_PAGE = (
    b"<!doctype html><meta charset='utf-8'><title>Token needed</title>"
    b"<p>This page needs your labeller token: open the link you were given, "
    b"<code>http://HOST:PORT/?token=YOUR_TOKEN</code>.</p>\n"
)


class LabelServer(ThreadingHTTPServer):
    """A threading HTTP server that answers labelling requests from one :class:`LabelStore`.

    Args:
        address: ``(host, port)`` to bind; port 0 picks a free one (see ``server_address``).
        store: The labelling directory served.
        log_errors: Write one compact line per refused request (status >= 400) to stderr; never tokens.
    """

    daemon_threads = True

    def __init__(self, address: tuple[str, int], store: LabelStore, *, log_errors: bool = False) -> None:
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        self.store = store
        self.log_errors = log_errors
        self.page = _load_page()
        super().__init__(address, _Handler)

    @property
    def url(self) -> str:
        """The base URL the server listens on, such as ``http://127.0.0.1:8765``."""
        host, port = self.server_address[:2]
        return f"http://[{host}]:{port}" if ":" in str(host) else f"http://{host}:{port}"


def _load_page() -> bytes:
    """The labelling page, read from the package data (``pbrl_envs/human/static/index.html``)."""
    page = resources.files("pbrl_envs.human").joinpath("static").joinpath("index.html")
    try:
        return page.read_bytes()
    except FileNotFoundError as error:
        raise FileNotFoundError(
            "pbrl_envs/human/static/index.html is missing from the installed package (package data)"
        ) from error


class _Handler(BaseHTTPRequestHandler):
    """One request: authenticate, route, answer. Only GET and POST exist; every other method is 405."""

    server: LabelServer
    protocol_version = "HTTP/1.0"
    server_version = "pbrl-label"
    sys_version = ""
    timeout = 30.0

    def __getattr__(self, name: str) -> Any:
        # BaseHTTPRequestHandler looks up do_<METHOD>; every method without a handler is a 405, not a 501.
        if name.startswith("do_"):
            return self._method_not_allowed
        raise AttributeError(name)

    # ------------------------------------------------------------------------------- routing
    def do_GET(self) -> None:  # noqa: N802 (the name http.server dispatches to)
        """The page, ``/api/next`` or a clip."""
        self._guarded(self._get)

    def do_POST(self) -> None:  # noqa: N802
        """``/api/label``."""
        self._guarded(self._post)

    def _get(self) -> None:
        path = self._route()
        labeller = self._labeller()
        if labeller is None:
            self._unauthorized(page=path == "/")
        elif path == "/":
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8")
        elif path == "/api/next":
            self._send_json(HTTPStatus.OK, _next_payload(self.server.store, labeller))
        elif match := _CLIP_PATH.fullmatch(path):
            self._send_clip(match.group(1), int(match.group(2)), labeller)
        else:
            self._not_found()

    def _post(self) -> None:
        labeller = self._labeller()
        if labeller is None or self._route() != "/api/label":
            self.close_connection = True
            self._drain(self._declared_length())
            if labeller is None:
                self._unauthorized(page=False)
            else:
                self._not_found()
        else:
            self._post_label(labeller)

    def _guarded(self, answer: Callable[[], None]) -> None:
        """Run ``answer``; an unexpected error becomes a bare 500 (with the traceback on stderr only)."""
        self._responded = False
        try:
            answer()
        except Exception:
            traceback.print_exc(file=sys.stderr)
            self.close_connection = True
            if not self._responded:
                self._send_json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": "internal error"})

    def _method_not_allowed(self) -> None:
        self.close_connection = True
        self._drain(self._declared_length())
        self._send_json(
            HTTPStatus.METHOD_NOT_ALLOWED,
            {"error": f"method {self.command} is not allowed; use GET or POST"},
            {"Allow": _ALLOWED_METHODS},
        )

    # ------------------------------------------------------------------------ authentication
    def _token(self) -> str | None:
        """The token of an ``Authorization: Bearer`` header if there is one, else of ``?token=``."""
        header = self.headers.get("Authorization")
        if header is not None:
            scheme, _, token = header.strip().partition(" ")
            return token.strip() if scheme.lower() == "bearer" else None
        try:
            values = parse_qs(self.path.partition("?")[2], max_num_fields=32).get("token", [])
        except ValueError:
            return None
        return values[0] if len(values) == 1 else None

    def _route(self) -> str:
        """The request's path, exactly as sent (no decoding, no normalisation), without the query."""
        return self.path.partition("?")[0]

    def _labeller(self) -> str | None:
        return self.server.store.labeller_for_token(self._token())

    def _unauthorized(self, *, page: bool) -> None:
        headers = {"WWW-Authenticate": 'Bearer realm="pbrl-label"'}
        if page:
            self._send(HTTPStatus.UNAUTHORIZED, _UNAUTHORIZED_PAGE, "text/html; charset=utf-8", headers)
        else:
            error = (
                "a valid labeller token is needed: ?token=YOUR_TOKEN or 'Authorization: Bearer YOUR_TOKEN'"
            )
            self._send_json(HTTPStatus.UNAUTHORIZED, {"error": error}, headers)

    # --------------------------------------------------------------------------------- clips
    def _send_clip(self, pair_id: str, side: int, labeller: str) -> None:
        store = self.server.store
        try:
            path = store.clip_for(pair_id, side, labeller)
            data = None if path is None or path.parent != store.clip_dir else path.read_bytes()
        except (OSError, ValueError):
            data = None
        if data is None:
            self._not_found()
        else:
            self._send(HTTPStatus.OK, data, media_type(path))

    # --------------------------------------------------------------------------------- label
    def _post_label(self, labeller: str) -> None:
        body = self._read_body()
        if body is None:
            return
        try:
            pair_id, answer = _parse_label_body(body)
            stored = self.server.store.record_label(pair_id, answer, labeller)
        except ValueError as error:
            self._send_json(HTTPStatus.BAD_REQUEST, {"stored": False, "error": str(error)})
        except KeyError as error:
            self._send_json(HTTPStatus.NOT_FOUND, {"stored": False, "error": str(error.args[0])})
        else:
            if stored:
                self._send_json(HTTPStatus.OK, {"stored": True})
            else:
                error = f"pair {pair_id} was answered already; the first answer stands"
                self._send_json(HTTPStatus.CONFLICT, {"stored": False, "error": error})

    def _read_body(self) -> bytes | None:
        """The request body, or ``None`` after answering 400, 411, 413 or 415 for a refused one."""
        lengths = self.headers.get_all("Content-Length") or []
        length = self._declared_length()
        content_type = (self.headers.get("Content-Type") or "").partition(";")[0].strip().lower()
        refusal: tuple[HTTPStatus, str] | None = None
        if "Transfer-Encoding" in self.headers:
            refusal = HTTPStatus.LENGTH_REQUIRED, "send the body with a Content-Length, not chunked"
        elif not lengths:
            refusal = HTTPStatus.LENGTH_REQUIRED, "a Content-Length header is needed"
        elif length is None:
            refusal = HTTPStatus.BAD_REQUEST, f"Content-Length {', '.join(lengths)!r} is not one byte count"
        elif length > MAX_BODY_BYTES:
            self._drain(length)
            refusal = HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"the body may have at most {MAX_BODY_BYTES} bytes"
        elif content_type != "application/json":
            self._drain(length)
            refusal = HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "send the body as Content-Type: application/json"
        if refusal is not None:
            self.close_connection = True
            self._send_json(refusal[0], {"stored": False, "error": refusal[1]})
            return None
        body = self.rfile.read(length)
        if len(body) != length:
            self.close_connection = True
            self._send_json(HTTPStatus.BAD_REQUEST, {"stored": False, "error": "the body ended early"})
            return None
        return body

    def _declared_length(self) -> int | None:
        """The body size of a single well-formed ``Content-Length`` header, else ``None``."""
        lengths = self.headers.get_all("Content-Length") or []
        if len(lengths) != 1 or not _CONTENT_LENGTH.fullmatch(lengths[0].strip()):
            return None
        return int(lengths[0])

    def _drain(self, length: int | None) -> None:
        """Read and drop a small refused body, so that closing the socket does not reset the answer."""
        if length is not None and length <= _DRAIN_BYTES and "Transfer-Encoding" not in self.headers:
            try:
                self.rfile.read(length)
            except OSError:
                pass

    # ----------------------------------------------------------------------------- responses
    def _not_found(self) -> None:
        self._send_json(HTTPStatus.NOT_FOUND, {"error": "not found"})

    def _send_json(
        self, status: HTTPStatus, payload: dict[str, Any], headers: dict[str, str] | None = None
    ) -> None:
        body = json.dumps(payload).encode("utf-8")
        self._send(status, body, "application/json", headers)

    def _send(
        self, status: HTTPStatus, body: bytes, content_type: str, headers: dict[str, str] | None = None
    ) -> None:
        self._responded = True
        self.send_response(status)
        for name, value in {**SECURITY_HEADERS, **(headers or {})}.items():
            self.send_header(name, value)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
        """Protocol errors raised by ``http.server`` itself (a bad request line, ...) as JSON."""
        self.close_connection = True
        self._send_json(HTTPStatus(code), {"error": message or HTTPStatus(code).phrase})

    # ------------------------------------------------------------------------------- logging
    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        """One compact line for a refused request, when the server logs errors; the query is left out."""
        if self.server.log_errors and str(code).isdigit() and int(code) >= 400:
            path = self._route() if hasattr(self, "path") else "-"
            sys.stderr.write(f"pbrl-label: {self.command or '-'} {path[:200]} -> {code}\n")

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (the name in http.server)
        """Silenced: the default line would carry the request's ``?token=``."""


def _next_payload(store: LabelStore, labeller: str) -> dict[str, Any]:
    """The answer of ``GET /api/next``: no run name, env, algorithm or step id, by construction."""
    pair = store.next_pair(labeller)
    return {
        "pair": None
        if pair is None
        else {"id": pair.pair_id, "clips": [f"/clip/{pair.pair_id}/0", f"/clip/{pair.pair_id}/1"]},
        "labeller": labeller,
        "answered": store.answered_by(labeller),
        "waiting": [
            {"run": run.number, "session": run.session, "pending": run.pending}
            for run in store.waiting_runs(labeller)
        ],
    }


def _parse_label_body(body: bytes) -> tuple[Any, Any]:
    """The ``pair`` and ``label`` of a ``POST /api/label`` body; ``ValueError`` names what is wrong."""
    expected = f'expected a JSON object {{"pair": ID, "label": one of {sorted(LABEL_VALUES)}}}'
    try:
        payload = json.loads(body.decode("utf-8"))
    except (ValueError, RecursionError) as error:
        raise ValueError(f"the body is not JSON ({error}); {expected}") from None
    if not isinstance(payload, dict):
        raise ValueError(f"the body is a JSON {type(payload).__name__}; {expected}")
    missing = [field for field in ("pair", "label") if field not in payload]
    if missing:
        raise ValueError(f"the body has no {' and no '.join(repr(f) for f in missing)}; {expected}")
    return payload["pair"], payload["label"]


def make_server(
    store: LabelStore, host: str = "127.0.0.1", port: int = 8765, *, log_errors: bool = False
) -> LabelServer:
    """Bind a labelling server over ``store`` (it does not serve until ``serve_forever()``).

    Args:
        store: The labelling directory.
        host: The address to bind; the loopback default keeps the app on this machine.
        port: The TCP port; 0 picks a free one (read it from ``server.server_address[1]``).
        log_errors: Write one compact stderr line per refused request (never the token).

    Returns:
        The bound :class:`LabelServer` (a ``ThreadingHTTPServer``).
    """
    return LabelServer((host, port), store, log_errors=log_errors)


def serve(
    directory: str | Path, host: str = "127.0.0.1", port: int = 8765, lease_s: float = LEASE_SECONDS
) -> None:
    """Serve the labelling directory ``directory`` until Ctrl-C.

    Args:
        directory: An existing labelling directory (``LabelStore(directory, create=False)``).
        host: The address to bind.
        port: The TCP port.
        lease_s: Seconds a pair shown to one labeller is kept from the others.

    Raises:
        FileNotFoundError: ``directory`` is not a labelling directory.
        ValueError: ``lease_s`` is not positive.
    """
    store = LabelStore(directory, create=False, lease_s=lease_s)
    server = make_server(store, host, port, log_errors=True)
    print(f"Labelling {store.directory}")
    print(f"Open {server.url}/?token=YOUR_TOKEN  (each labeller uses their own token; Ctrl-C stops)")
    if not _is_loopback(host):
        print(f"Warning: {host} is reachable from other machines and tokens travel unencrypted over HTTP.")
    sys.stdout.flush()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("\nStopped.")
    finally:
        server.server_close()


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"
