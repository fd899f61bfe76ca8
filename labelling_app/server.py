"""Run the app on waitress, a production WSGI server (never Flask's dev server).

:func:`serve_in_thread` runs it in a background thread on a free port: tests, the bench
and the demo talk to the real server over HTTP on 127.0.0.1.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from waitress import create_server

DEFAULT_THREADS = 8
POLL_S = 0.05  # how long stop() waits at most for the poll to notice


def serve_in_thread(
    app, host: str = "127.0.0.1", port: int = 0, threads: int = DEFAULT_THREADS
) -> tuple[str, Callable[[], None]]:
    """Start waitress in a daemon thread; returns ``(base_url, stop)``. ``port=0`` picks a free port."""
    server = create_server(app, host=host, port=port, threads=threads, ident="graspkit-label")
    stopping = threading.Event()

    def run() -> None:
        # waitress's own loop, one poll at a time, so shutdown happens in this thread
        # (closing sockets from another thread while it polls them is a race). The short
        # poll timeout is what wakes it for stop(): pulling waitress's trigger from the
        # stopping thread wrote to a pipe fd that CI once found already closed (EBADF),
        # and a write to a stale fd number could land in another open file.
        while not stopping.is_set():
            server.asyncore.loop(timeout=POLL_S, map=server._map, use_poll=True, count=1)
        logging.getLogger("waitress").setLevel(logging.ERROR)
        while server._map:
            for channel in list(server._map.values()):
                channel.handle_close()
        server.task_dispatcher.shutdown()

    thread = threading.Thread(target=run, name="waitress", daemon=True)
    thread.start()
    base_url = f"http://{host}:{server.effective_port}"

    def stop() -> None:
        if stopping.is_set():
            return
        stopping.set()
        thread.join(timeout=10)

    return base_url, stop


def serve(
    app,
    host: str = "127.0.0.1",
    port: int = 8000,
    threads: int = DEFAULT_THREADS,
    on_ready: Callable[[str], None] | None = None,
) -> None:
    """Serve in the foreground until Ctrl-C; ``on_ready(base_url)`` runs once the port is bound."""
    server = create_server(app, host=host, port=port, threads=threads, ident="graspkit-label")
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    base_url = f"http://{shown}:{server.effective_port}"
    print(f"labelling app on {base_url}/ (admin: {base_url}/admin/); Ctrl-C stops", flush=True)
    if on_ready is not None:
        on_ready(base_url)
    server.run()
