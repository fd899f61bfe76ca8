"""SQLite connection handling, the only module that knows the database is SQLite.

Every connection runs in autocommit mode and writes go through :func:`transaction`,
which takes the write lock up front (``BEGIN IMMEDIATE``) so concurrent submissions
queue on ``busy_timeout`` instead of failing half-way. WAL mode lets readers (the admin
page, exports) run while labellers write. In Flask, one connection per request lives in
``g`` and is closed at teardown (the flaskr pattern).
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

from flask import Flask, current_app, g

SCHEMA_VERSION = "1"
BUSY_TIMEOUT_MS = 10_000


def connect(db_path: str | Path, synchronous: str = "FULL") -> sqlite3.Connection:
    """Open the store: WAL journal, foreign keys on, rows addressable by column name.

    ``synchronous=FULL`` (default) syncs the WAL on every commit, so an acknowledged
    ranking survives even a power cut; ``NORMAL`` survives a crashed or killed server
    process but not the machine losing power.
    """
    conn = sqlite3.connect(
        str(db_path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None, check_same_thread=False
    )
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA foreign_keys = ON")
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if str(mode).lower() != "wal" and str(db_path) != ":memory:":
        raise RuntimeError(f"{db_path}: SQLite refused WAL mode (got {mode!r}); use a local disk")
    if synchronous.upper() not in ("FULL", "NORMAL"):
        raise ValueError(f"synchronous must be FULL or NORMAL, got {synchronous!r}")
    conn.execute(f"PRAGMA synchronous = {synchronous.upper()}")
    return conn


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One atomic write: everything inside commits together or not at all."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    else:
        conn.execute("COMMIT")


def create_schema(conn: sqlite3.Connection) -> None:
    """Create the tables if missing (idempotent); never drops or rewrites data."""
    sql = resources.files("labelling_app").joinpath("schema.sql").read_text(encoding="utf-8")
    conn.executescript(sql)
    conn.execute(
        "INSERT INTO meta (key, value) VALUES ('schema_version', ?) ON CONFLICT (key) DO NOTHING",
        (SCHEMA_VERSION,),
    )


# -- Flask glue ----------------------------------------------------------------------------
# One connection per worker thread and app, reused across requests: closing the last
# connection to a WAL database checkpoints it, which cost ~10 ms per request. Waitress
# threads live as long as the server, so this is a small fixed pool.
def get_db() -> sqlite3.Connection:
    if "db" not in g:
        local = current_app.extensions["graspkit_db"]
        conn = getattr(local, "conn", None)
        if conn is None:
            conn = local.conn = connect(
                current_app.config["DATABASE"], current_app.config.get("SQLITE_SYNCHRONOUS", "FULL")
            )
        g.db = conn
    return g.db


def close_db(_exc: BaseException | None = None) -> None:
    db = g.pop("db", None)
    if db is not None and db.in_transaction:  # never leave a half-done write behind
        db.execute("ROLLBACK")


def init_app(app: Flask) -> None:
    app.extensions["graspkit_db"] = threading.local()
    app.teardown_appcontext(close_db)
