"""``--live``: serve a run to the Foxglove app while ``pirem train`` / ``pirem rollout`` runs it.

The server is :class:`pirem.store.live.LiveView`; this module checks the options, says
where to connect, and at the end sends what is still queued before stopping the server.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Optional

from rich.console import Console

#: Messages the live view still sends after the run before it stops (Ctrl-C skips them).
DRAIN_NOTE_ABOVE = 200


def observer_of(view) -> Optional[object]:
    """The store observer of a live view (None without one)."""
    return None if view is None else view.observe


@contextmanager
def live_session(live: bool, port: int, host: str, console: Console, input_error: type,
                 workers: bool = False) -> Iterator[object]:
    """A running :class:`~pirem.store.live.LiveView` (None without ``--live``); bad options or a
    port that cannot be bound raise ``input_error`` (the caller's bad-input exception: exit 2)."""
    from pirem.store.layouts import LAYOUT_DIR
    from pirem.store.live import DEFAULT_HOST, DEFAULT_PORT, LiveView, is_loopback

    if not live:
        if port != DEFAULT_PORT or host != DEFAULT_HOST:
            raise input_error(["--port and --live-host set up the live view: add --live"])
        yield None
        return
    if workers:
        raise input_error(["--live serves one run; it cannot be combined with --workers"])
    if not 1 <= port <= 65535:
        raise input_error([f"--port {port}: expected a port number from 1 to 65535"])
    try:
        view = LiveView(host=host, port=port)
    except RuntimeError as e:   # the SDK could not bind host:port
        raise input_error([f"--live: cannot serve on {host}:{port}: {e} (choose another --port or --live-host)"]
                          ) from None
    if not is_loopback(host):
        console.print(f"warning: the live view listens on {host}:{view.port} (--live-host): other machines that reach "
                      "this address can watch the run; the default 127.0.0.1 serves this machine only")
    console.print(f"live view: open {view.url} in Foxglove (Open connection > Foxglove WebSocket); layouts to "
                  f"import: {LAYOUT_DIR}/{{pendulum,plate,robot}}.json, or pirem replay RUN --layout FILE")
    try:
        yield view
        if view.pending > DRAIN_NOTE_ABOVE:
            console.print(f"live view: sending the last {view.pending} messages at real time (Ctrl-C stops)")
        view.drain()
    finally:
        view.close()
        if view.failures:
            for topic, n in sorted(view.failures.items()):
                console.print(f"warning: live view: {n} messages on {topic} could not be sent: {view.errors[topic]}")
