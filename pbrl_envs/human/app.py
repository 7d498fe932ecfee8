"""The labelling app: one page, a two-call JSON API and the clips, over a :class:`LabelStore`.

An ASGI app on Starlette's requests, responses and error middleware; :mod:`pbrl_envs.human.server` serves
it with uvicorn. Every request (the page, the API, the clips) must carry a labeller's token, as
``?token=...`` or as ``Authorization: Bearer ...``; anything else is answered 401, whatever the path.
The page and the API never show which run, env or algorithm a pair comes from: a pair is its random id
and two clip URLs, and a waiting run is its number, its newest session and its pending count.

Routes are matched on the request path exactly as sent (no decoding, no normalisation), after the
token is checked, which is why the app routes itself instead of using Starlette's router (that matches
the decoded path and answers 404 before any authentication):
    ``GET /``: the labelling page (``static/index.html``).
    ``GET /api/next``: ``{"pair": {"id", "clips"} | null, "labeller", "answered", "waiting"}``; the pair is
    leased to the labeller (:meth:`LabelStore.next_pair`), null when none is free.
    ``POST /api/label``: body ``{"pair": ID, "label": "left" | "right" | "equal" | "skip"}``; 200
    ``{"stored": true}``; 409 ``{"stored": false, "reason": "answered" | "leased"}`` when the pair was
    answered already (``"by_you"``: by this labeller, e.g. a resent answer whose first reply was lost) or
    is leased to another labeller; 400 for a malformed body, 404 for a pair this labeller cannot answer,
    408 for a body that does not arrive in time, 411/415 for a body without a length or not JSON, 413 for
    a body over :data:`MAX_BODY_BYTES`.
    ``GET /clip/<pair id>/<0|1>``: the side's clip (``video/webm``, or ``image/webp`` in older labelling
    directories: the type follows the file's extension), found only through
    :meth:`LabelStore.clip_for` (the request path never becomes a file path).
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from importlib import resources
from typing import Any
from urllib.parse import parse_qs

from pbrl_envs.extras import require

# Before Starlette is imported, so that its absence names the extra.
require("human", ("starlette", "anyio"), "the labelling app (pbrl_envs.human.app)")

import anyio  # noqa: E402
from starlette.requests import ClientDisconnect, Request  # noqa: E402
from starlette.responses import Response  # noqa: E402
from starlette.types import Receive, Scope, Send  # noqa: E402

from pbrl_envs.human.encode import media_type  # noqa: E402
from pbrl_envs.human.store import LABEL_VALUES, LabelStore, PairLeased  # noqa: E402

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
"""Sent with every response, the server's own error answers included."""

_CLIP_PATH = re.compile(r"/clip/([0-9a-f]{32})/([01])")
_CONTENT_LENGTH = re.compile(r"[0-9]{1,12}")
_ALLOWED_METHODS = "GET, POST"
TOO_LARGE = "the request's line and headers exceed {} bytes"
"""The error of a 431, whether the app or the server's protocol (a head split over reads) refuses it."""
_UNAUTHORIZED_PAGE = (
    b"<!doctype html><meta charset='utf-8'><title>Token needed</title>"
    b"<p>This page needs your labeller token: open the link you were given, "
    b"<code>http://HOST:PORT/?token=YOUR_TOKEN</code>.</p>\n"
)


@dataclass(frozen=True)
class ServerLimits:
    """What one labelling server accepts; the defaults fit a lab of labellers on one machine's page.

    Attributes:
        backlog: Connections the kernel queues before the server accepts them (``listen``'s backlog).
        keep_alive_s: An idle kept-alive connection is closed after this many seconds (whole seconds).
        request_timeout_s: A request's line and headers must arrive within this many seconds of the
            connection (or of the previous answer); a client that trickles them is answered 408 and closed.
        body_timeout_s: A ``POST`` body must arrive within this many seconds of its headers (else 408).
        max_connections: Open connections beyond this are answered 503 (uvicorn's concurrency limit).
        max_header_bytes: A request line plus headers over this many bytes is answered 431 and closed.
        store_threads: Threads that run the store's SQLite calls (the rest of the server is one event
            loop, so a slow client holds no thread).
        shutdown_s: Seconds :meth:`LabelServer.shutdown` waits for requests in flight.
    """

    backlog: int = 1024
    keep_alive_s: int = 5
    request_timeout_s: float = 10.0
    body_timeout_s: float = 10.0
    max_connections: int = 1024
    max_header_bytes: int = 8192
    store_threads: int = 8
    shutdown_s: int = 5

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"ServerLimits.{name} must be a positive number, got {value!r}")


class LabelApp:
    """The ASGI app: authenticate, route on the raw path, answer. Only GET and POST exist (else 405).

    Args:
        store: The labelling directory.
        limits: The body timeout and the store's thread count are read from it.
        log: Called with (method, path without query, status) for every refused request, if given.
    """

    def __init__(
        self,
        store: LabelStore,
        limits: ServerLimits,
        log: Callable[[str, str, int], None] | None = None,
    ) -> None:
        self.store = store
        self.limits = limits
        self.log = log
        self.page = _load_page()
        self._limiter: anyio.CapacityLimiter | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Answer one HTTP request (other ASGI scopes, such as websockets, are not served)."""
        if scope["type"] != "http":
            return
        request = Request(scope, receive)
        head = (
            len(scope["raw_path"])
            + len(scope["query_string"])
            + sum(len(k) + len(v) for k, v in scope["headers"])
        )
        if head > self.limits.max_header_bytes:  # a whole head that came in one read, which h11 lets through
            error = TOO_LARGE.format(self.limits.max_header_bytes)
            response = _json(
                HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE, {"stored": False, "error": error}, close=True
            )
        else:
            response = await self._answer(request)
        if response is None:  # the client went away
            return
        if self.log is not None and response.status_code >= 400:
            self.log(request.method, _route(request), response.status_code)
        await response(scope, receive, send)

    async def _store(self, call: Callable[..., Any], *args: Any) -> Any:
        """Run a (blocking, SQLite) store call on one of the store's threads."""
        if self._limiter is None:
            self._limiter = anyio.CapacityLimiter(self.limits.store_threads)
        return await anyio.to_thread.run_sync(call, *args, limiter=self._limiter)

    async def _answer(self, request: Request) -> Response | None:
        if request.method not in ("GET", "POST"):
            await self._drain(request)
            error = f"method {request.method} is not allowed; use GET or POST"
            return _json(
                HTTPStatus.METHOD_NOT_ALLOWED, {"error": error}, {"Allow": _ALLOWED_METHODS}, close=True
            )
        labeller = await self._store(self.store.labeller_for_token, _token(request))
        path = _route(request)
        if request.method == "POST":
            if labeller is not None and path == "/api/label":
                return await self._post_label(request, labeller)
            await self._drain(request)
            return _unauthorized(page=False) if labeller is None else _not_found(close=True)
        if labeller is None:
            return _unauthorized(page=path == "/")
        if path == "/":
            return _response(HTTPStatus.OK, self.page, "text/html; charset=utf-8")
        if path == "/api/next":
            return _json(HTTPStatus.OK, await self._store(_next_payload, self.store, labeller))
        if match := _CLIP_PATH.fullmatch(path):
            return await self._clip(match.group(1), int(match.group(2)), labeller)
        return _not_found()

    async def _clip(self, pair_id: str, side: int, labeller: str) -> Response:
        def read() -> tuple[bytes, str] | None:
            try:
                path = self.store.clip_for(pair_id, side, labeller)
                if path is None or path.parent != self.store.clip_dir:
                    return None
                return path.read_bytes(), media_type(path)
            except (OSError, ValueError):
                return None

        clip = await self._store(read)
        return _not_found() if clip is None else _response(HTTPStatus.OK, clip[0], clip[1])

    async def _post_label(self, request: Request, labeller: str) -> Response | None:
        body = await self._read_body(request)
        if not isinstance(body, bytes):
            return body
        try:
            pair_id, answer = _parse_label_body(body)
            stored = await self._store(
                lambda: self.store.record_label(pair_id, answer, labeller, holder_only=True)
            )
        except ValueError as error:
            return _json(HTTPStatus.BAD_REQUEST, {"stored": False, "error": str(error)})
        except KeyError as error:
            return _json(HTTPStatus.NOT_FOUND, {"stored": False, "error": str(error.args[0])})
        except PairLeased as error:
            return _json(HTTPStatus.CONFLICT, {"stored": False, "reason": "leased", "error": str(error)})
        if stored:
            return _json(HTTPStatus.OK, {"stored": True})
        (first,) = await self._store(self.store.labels, [pair_id])
        error = f"pair {pair_id} was answered already; the first answer stands"
        by_you = first.labeller == labeller
        return _json(
            HTTPStatus.CONFLICT, {"stored": False, "reason": "answered", "by_you": by_you, "error": error}
        )

    async def _read_body(self, request: Request) -> bytes | Response | None:
        """The request body; or the 400, 408, 411, 413 or 415 answer to a refused one; ``None``: gone."""
        lengths = request.headers.getlist("content-length")
        length = _declared_length(request)
        content_type = request.headers.get("content-type", "").partition(";")[0].strip().lower()
        refusal: tuple[HTTPStatus, str] | None = None
        if "transfer-encoding" in request.headers:
            refusal = HTTPStatus.LENGTH_REQUIRED, "send the body with a Content-Length, not chunked"
        elif not lengths:
            refusal = HTTPStatus.LENGTH_REQUIRED, "a Content-Length header is needed"
        elif length is None:
            refusal = HTTPStatus.BAD_REQUEST, f"Content-Length {', '.join(lengths)!r} is not one byte count"
        elif length > MAX_BODY_BYTES:
            await self._drain(request)
            refusal = HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"the body may have at most {MAX_BODY_BYTES} bytes"
        elif content_type != "application/json":
            await self._drain(request)
            refusal = HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "send the body as Content-Type: application/json"
        if refusal is not None:
            return _json(refusal[0], {"stored": False, "error": refusal[1]}, close=True)
        try:
            body = await asyncio.wait_for(request.body(), self.limits.body_timeout_s)
        except asyncio.TimeoutError:
            error = f"the body did not arrive within {self.limits.body_timeout_s:g} s"
            return _json(HTTPStatus.REQUEST_TIMEOUT, {"stored": False, "error": error}, close=True)
        except ClientDisconnect:
            return None
        if len(body) != length:
            return _json(
                HTTPStatus.BAD_REQUEST, {"stored": False, "error": "the body ended early"}, close=True
            )
        return body

    async def _drain(self, request: Request) -> None:
        """Read and drop a small refused body, so that closing the socket does not reset the answer."""
        length = _declared_length(request)
        if length is None or length > _DRAIN_BYTES or "transfer-encoding" in request.headers:
            return
        try:
            await asyncio.wait_for(request.body(), self.limits.body_timeout_s)
        except (asyncio.TimeoutError, ClientDisconnect):
            pass


def _route(request: Request) -> str:
    """The request's path, exactly as sent (no decoding, no normalisation), without the query."""
    return request.scope.get("raw_path", b"").decode("latin-1").partition("?")[0]


def _token(request: Request) -> str | None:
    """The token of an ``Authorization: Bearer`` header if there is one, else of ``?token=``."""
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, token = header.strip().partition(" ")
        return token.strip() if scheme.lower() == "bearer" else None
    try:
        query = request.scope.get("query_string", b"").decode("latin-1")
        values = parse_qs(query, max_num_fields=32).get("token", [])
    except ValueError:
        return None
    return values[0] if len(values) == 1 else None


def _declared_length(request: Request) -> int | None:
    """The body size of a single well-formed ``Content-Length`` header, else ``None``."""
    lengths = request.headers.getlist("content-length")
    if len(lengths) != 1 or not _CONTENT_LENGTH.fullmatch(lengths[0].strip()):
        return None
    return int(lengths[0])


def _response(
    status: HTTPStatus,
    body: bytes,
    content_type: str,
    headers: dict[str, str] | None = None,
    close: bool = False,
) -> Response:
    """An answer; uvicorn adds the :data:`SECURITY_HEADERS` to every response (its ``headers`` setting)."""
    extra = {**(headers or {}), **({"Connection": "close"} if close else {})}
    return Response(body, status_code=int(status), headers=extra, media_type=content_type)


def _json(
    status: HTTPStatus, payload: dict[str, Any], headers: dict[str, str] | None = None, close: bool = False
) -> Response:
    return _response(status, json.dumps(payload).encode("utf-8"), "application/json", headers, close)


def _not_found(close: bool = False) -> Response:
    return _json(HTTPStatus.NOT_FOUND, {"error": "not found"}, close=close)


def _unauthorized(*, page: bool) -> Response:
    headers = {"WWW-Authenticate": 'Bearer realm="pbrl-label"'}
    if page:
        return _response(HTTPStatus.UNAUTHORIZED, _UNAUTHORIZED_PAGE, "text/html; charset=utf-8", headers)
    error = "a valid labeller token is needed: ?token=YOUR_TOKEN or 'Authorization: Bearer YOUR_TOKEN'"
    return _json(HTTPStatus.UNAUTHORIZED, {"error": error}, headers)


def internal_error(request: Request, error: Exception) -> Response:
    """An unexpected error: a bare 500 (uvicorn writes the traceback to stderr, never to the client)."""
    return _json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": "internal error"}, close=True)


def _load_page() -> bytes:
    """The labelling page, read from the package data (``pbrl_envs/human/static/index.html``)."""
    page = resources.files("pbrl_envs.human").joinpath("static").joinpath("index.html")
    try:
        return page.read_bytes()
    except FileNotFoundError as error:
        raise FileNotFoundError(
            "pbrl_envs/human/static/index.html is missing from the installed package (package data)"
        ) from error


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
