"""``pbrl-label serve``: the labelling app (:mod:`pbrl_envs.human.app`) served by uvicorn, its limits set.

:class:`ServerLimits` bounds what one server accepts: listen backlog, keep-alive, request-head and body
timeouts, connections, header and body sizes. :class:`LabelServer` binds the socket when it is made (so a
port in use is a one-line error at once) and has ``socketserver``'s interface: ``serve_forever``,
``shutdown``, ``server_close``, ``server_address``.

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

import asyncio
import errno
import ipaddress
import json
import socket
import sys
import threading
from collections.abc import Callable
from http import HTTPStatus
from pathlib import Path

from pbrl_envs.extras import require

# Before uvicorn and Starlette are imported, so that their absence names the extra.
require("human", ("starlette", "uvicorn"), "pbrl-label serve (pbrl_envs.human.server)")

import uvicorn  # noqa: E402
from starlette.middleware.errors import ServerErrorMiddleware  # noqa: E402
from uvicorn.protocols.http.h11_impl import H11Protocol  # noqa: E402

from pbrl_envs.human.app import (  # noqa: E402
    CONTENT_SECURITY_POLICY,
    MAX_BODY_BYTES,
    SECURITY_HEADERS,
    TOO_LARGE,
    LabelApp,
    ServerLimits,
    internal_error,
)
from pbrl_envs.human.store import LEASE_SECONDS, LabelStore  # noqa: E402

__all__ = [
    "CONTENT_SECURITY_POLICY", "MAX_BODY_BYTES", "SECURITY_HEADERS", "LabelServer", "ServerLimits",
    "make_server", "serve",
]  # fmt: skip

_LINGER_S = 1.0
"""After refusing a request head, what the client still sends is dropped until it pauses this long."""


class LabelServer:
    """A bound labelling server over one :class:`LabelStore` (uvicorn, on a socket bound at construction).

    The interface of ``socketserver``'s servers: :meth:`serve_forever` (from any thread), :meth:`shutdown`
    (from another thread; it returns once serving stopped), :meth:`server_close`, :attr:`server_address`.

    Args:
        address: ``(host, port)`` to bind; port 0 picks a free one (see ``server_address``).
        store: The labelling directory served.
        log_errors: Write one compact line per refused request (status >= 400) to stderr; never tokens.
        limits: The server's limits.

    Raises:
        ValueError: The address cannot be served: the port is in use or out of range, the host does not
            resolve or is not an address of this machine (one line, naming it).
    """

    def __init__(
        self,
        address: tuple[str, int],
        store: LabelStore,
        *,
        log_errors: bool = False,
        limits: ServerLimits | None = None,
    ) -> None:
        self.store = store
        self.log_errors = log_errors
        self.limits = limits or ServerLimits()
        self.socket = _bind(address[0], address[1], self.limits.backlog)
        self.server_address = self.socket.getsockname()
        app = LabelApp(store, self.limits, log=self._log if log_errors else None)
        config = uvicorn.Config(
            ServerErrorMiddleware(app, handler=internal_error),
            http=_protocol_class(self.limits, self._log if log_errors else None),
            lifespan="off",
            log_config=None,
            log_level="error",
            access_log=False,
            server_header=False,
            date_header=True,
            headers=[("Server", "pbrl-label"), *SECURITY_HEADERS.items()],
            backlog=self.limits.backlog,
            timeout_keep_alive=self.limits.keep_alive_s,
            limit_concurrency=self.limits.max_connections,
            h11_max_incomplete_event_size=self.limits.max_header_bytes,
            timeout_graceful_shutdown=self.limits.shutdown_s,
        )
        self._server = uvicorn.Server(config)
        self._stopped = threading.Event()
        self._stopped.set()

    @property
    def url(self) -> str:
        """The base URL the server listens on, such as ``http://127.0.0.1:8765``."""
        host, port = self.server_address[:2]
        return f"http://[{host}]:{port}" if ":" in str(host) else f"http://{host}:{port}"

    @property
    def open_connections(self) -> int:
        """Connections the server holds right now."""
        return len(self._server.server_state.connections)

    def serve_forever(self, poll_interval: float | None = None) -> None:
        """Serve until :meth:`shutdown` (or Ctrl-C in the main thread); ``poll_interval`` is not needed."""
        self._stopped.clear()
        try:
            self._server.run(sockets=[self.socket])
        finally:
            self._stopped.set()

    def shutdown(self) -> None:
        """Stop :meth:`serve_forever` (running in another thread) and wait until it has returned."""
        self._server.should_exit = True
        self._stopped.wait()

    def server_close(self) -> None:
        """Close the listening socket."""
        self.socket.close()

    def _log(self, method: str, path: str, status: int) -> None:
        sys.stderr.write(f"pbrl-label: {method or '-'} {path[:200]} -> {status}\n")


def _bind(host: str, port: int, backlog: int) -> socket.socket:
    """A listening TCP socket on ``host:port``; a ``ValueError`` saying why it cannot be had."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"port must be 0..65535 (0: a free one), got {port!r}")
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
    except (socket.gaierror, UnicodeError) as error:
        reason = error.strerror if isinstance(error, socket.gaierror) else str(error)
        raise ValueError(f"cannot serve on host {host!r}: it does not resolve ({reason})") from None
    listener = socket.socket(family, kind, proto)
    try:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(address)
        listener.listen(backlog)
    except OSError as error:
        listener.close()
        reasons = {
            errno.EADDRINUSE: "the port is in use (pick another with --port, or 0 for a free one)",
            errno.EADDRNOTAVAIL: "the host is not an address of this machine",
            errno.EACCES: "permission denied (ports below 1024 need privileges)",
        }
        reason = reasons.get(error.errno, error.strerror or str(error))
        raise ValueError(f"cannot serve on {host}:{port}: {reason}") from None
    listener.setblocking(False)
    return listener


# --------------------------------------------------------------------------- the HTTP protocol
def _protocol_class(limits: ServerLimits, log: Callable[[str, str, int], None] | None) -> type[H11Protocol]:
    """The h11 protocol of uvicorn with a deadline on each request's head, and JSON protocol errors.

    uvicorn times out idle kept-alive connections, but a connection that has sent part of a request
    (or nothing at all) waits for the rest forever. Here a request's line and headers must arrive
    within ``limits.request_timeout_s`` of the connection or of the previous answer; else the client is
    answered 408 and the connection closed. A malformed or oversized request head is answered with a
    proper 400 status line and JSON body (with the security headers), not uvicorn's plain text.
    """
    security = [(name.lower().encode(), value.encode()) for name, value in SECURITY_HEADERS.items()]

    class TimedH11Protocol(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            self._head_deadline: asyncio.TimerHandle | None = None
            self._lingering: asyncio.TimerHandle | None = None
            super().connection_made(transport)
            self._arm_head_deadline()

        def _arm_head_deadline(self) -> None:
            self._disarm_head_deadline()
            self._head_deadline = self.loop.call_later(limits.request_timeout_s, self._head_timed_out)

        def _disarm_head_deadline(self) -> None:
            if self._head_deadline is not None:
                self._head_deadline.cancel()
                self._head_deadline = None

        def handle_events(self) -> None:
            cycle = self.cycle
            super().handle_events()
            if self.cycle is not cycle:  # a whole request head arrived: the app's body timeout takes over
                self._disarm_head_deadline()

        def on_response_complete(self) -> None:
            if not self.transport.is_closing():
                self._arm_head_deadline()  # the next request on this connection gets its own deadline
            super().on_response_complete()  # (which may start a pipelined request: that disarms it again)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm_head_deadline()
            if self._lingering is not None:
                self._lingering.cancel()
            super().connection_lost(exc)

        def _head_timed_out(self) -> None:
            self._head_deadline = None
            waiting = self.cycle is None or self.cycle.response_complete
            if waiting and not self.transport.is_closing():
                seconds = f"{limits.request_timeout_s:g}"
                self._refuse(HTTPStatus.REQUEST_TIMEOUT, f"the request did not arrive within {seconds} s")

        def send_400_response(self, msg: str) -> None:
            if len(self.conn.trailing_data[0]) > limits.max_header_bytes:  # h11: "receive buffer too long"
                status, error = (
                    HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE,
                    TOO_LARGE.format(limits.max_header_bytes),
                )
            else:
                status, error = HTTPStatus.BAD_REQUEST, "malformed HTTP request"
            if log is not None:
                log("-", "-", status)
            self._refuse(status, error)

        def data_received(self, data: bytes) -> None:
            if self._lingering is not None:  # refused: the rest is read and dropped (see _refuse)
                self._lingering.cancel()
                if self.loop.time() - self._linger_start > 5 * _LINGER_S:
                    self.transport.close()  # a client that keeps sending gets no longer than that
                else:
                    self._lingering = self.loop.call_later(_LINGER_S, self.transport.close)
                return
            super().data_received(data)

        def _refuse(self, status: HTTPStatus, error: str) -> None:
            """Answer ``status`` outside any request cycle (none was parsed; nothing stored), then close.

            The close lingers: the answer is sent with a FIN, and what the client still sends is read and
            dropped until it pauses for :data:`_LINGER_S` (five times that at most), so that the kernel
            does not reset the connection, and the answer with it, over unread data.
            """
            body = json.dumps({"stored": False, "error": error}).encode()
            head = [f"HTTP/1.1 {int(status)} {status.phrase}".encode()]
            headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
            for name, value in [*headers, (b"connection", b"close"), (b"server", b"pbrl-label"), *security]:
                head.append(name + b": " + value)
            self.transport.write(b"\r\n".join(head) + b"\r\n\r\n" + body)
            self._disarm_head_deadline()
            if self.transport.can_write_eof():
                self.transport.write_eof()
                self._linger_start = self.loop.time()
                self._lingering = self.loop.call_later(_LINGER_S, self.transport.close)
            else:
                self.transport.close()

    return TimedH11Protocol


def make_server(
    store: LabelStore,
    host: str = "127.0.0.1",
    port: int = 8765,
    *,
    log_errors: bool = False,
    limits: ServerLimits | None = None,
) -> LabelServer:
    """Bind a labelling server over ``store`` (it does not serve until ``serve_forever()``).

    Args:
        store: The labelling directory.
        host: The address to bind; the loopback default keeps the app on this machine.
        port: The TCP port; 0 picks a free one (read it from ``server.server_address[1]``).
        log_errors: Write one compact stderr line per refused request (never the token).
        limits: The server's limits (:class:`ServerLimits`; its defaults when ``None``).

    Returns:
        The bound :class:`LabelServer`.

    Raises:
        ValueError: The address cannot be served (port in use or out of range, host unresolvable or
            not of this machine).
    """
    return LabelServer((host, port), store, log_errors=log_errors, limits=limits)


def serve(
    directory: str | Path, host: str = "127.0.0.1", port: int = 8765, lease_s: float = LEASE_SECONDS
) -> None:
    """Serve the labelling directory ``directory`` until Ctrl-C (or SIGTERM).

    Args:
        directory: An existing labelling directory (``LabelStore(directory, create=False)``).
        host: The address to bind.
        port: The TCP port.
        lease_s: Seconds a pair shown to one labeller is kept from the others.

    Raises:
        FileNotFoundError: ``directory`` is not a labelling directory.
        ValueError: ``lease_s`` is not positive, or the address cannot be served.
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
