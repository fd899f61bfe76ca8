"""The labelling web app: labellers rank grasps for each eye-view photo; an admin watches.

Built like Flask's tutorial app: :func:`create_app` is the factory, pages and the JSON
API are blueprints, ``db`` holds the connection handling. Secrets (session key, admin
password hash) are made on first run in the instance folder. Run it with a real WSGI
server: ``graspkit label serve`` (waitress) or :func:`labelling_app.server.serve_in_thread`.
"""

from __future__ import annotations

import hmac
import os
import secrets as _secrets
from pathlib import Path

from flask import Flask, abort, g, jsonify, render_template, request, session
from werkzeug.exceptions import HTTPException

from . import db
from .store import StoreError

API_PREFIX = "/api/"

__all__ = ["create_app", "import_images", "add_labeller", "export_rankings", "init_study"]


def __getattr__(name: str):
    """Library calls for scripts and the demo, imported lazily (OpenCV, pyarrow are heavy)."""
    if name == "import_images":
        from .importer import import_images

        return import_images
    if name in ("add_labeller", "init_study"):
        from . import study

        return getattr(study, name)
    if name == "export_rankings":
        from .export import export_rankings

        return export_rankings
    raise AttributeError(f"module 'labelling_app' has no attribute {name!r}")


def csrf_token() -> str:
    """The session's CSRF token (made on first use); every form and API POST must echo it."""
    tok = session.get("csrf")
    if not tok:
        tok = session["csrf"] = _secrets.token_urlsafe(24)
    return tok


def _check_csrf() -> None:
    if request.method in ("GET", "HEAD", "OPTIONS"):
        return
    if request.path.startswith(API_PREFIX) and "lab" not in session:
        if g.get("stale_session"):
            abort(401, description="your sign-in link was replaced; use the new link you were sent")
        abort(401, description="not signed in; open your personal sign-in link first")
    sent = request.headers.get("X-CSRF-Token")
    if sent is None and request.mimetype in ("application/x-www-form-urlencoded", "multipart/form-data"):
        sent = request.form.get("csrf_token")
    expected = session.get("csrf")
    if not sent or not expected or not hmac.compare_digest(str(sent), str(expected)):
        abort(403, description="missing or wrong CSRF token; reload the page and try again")


def create_app(test_config: dict | None = None) -> Flask:
    """Make the app. ``test_config`` overrides config; useful keys: ``DATABASE`` (SQLite file),
    ``INSTANCE_PATH`` (where secrets live), ``ADMIN_PASSWORD`` (set the admin password),
    ``SQLITE_SYNCHRONOUS`` (``FULL``/``NORMAL``), ``ADMIN_LOGIN_MAX_FAILURES`` and
    ``ADMIN_LOGIN_WINDOW_S`` (admin sign-in throttle, default 5 wrong passwords per 15 min).
    ``<instance>/config.py`` is read first if present."""
    cfg = dict(test_config or {})
    instance_path = cfg.pop("INSTANCE_PATH", None)
    app = Flask(
        __name__,
        instance_path=str(Path(instance_path).resolve()) if instance_path else None,
        instance_relative_config=True,
    )
    app.config.from_mapping(
        DATABASE=os.path.join(app.instance_path, "labels.sqlite"),
        MAX_CONTENT_LENGTH=32 * 1024,  # a ranking is a few hundred bytes; anything huge is refused
        SESSION_COOKIE_HTTPONLY=True,
        SESSION_COOKIE_SAMESITE="Lax",
        PERMANENT_SESSION_LIFETIME=60 * 60 * 24 * 60,
        JSON_SORT_KEYS=False,
    )
    app.config.from_pyfile("config.py", silent=True)  # e.g. SESSION_COOKIE_SECURE = True
    app.config.update(cfg)
    app.config["DATABASE"] = str(app.config["DATABASE"])

    from .instance_secrets import load_or_create

    secrets_data, new_password = load_or_create(app.instance_path, app.config.pop("ADMIN_PASSWORD", None))
    if not app.config.get("SECRET_KEY"):
        app.config["SECRET_KEY"] = secrets_data["secret_key"]
    app.config["ADMIN_PASSWORD_HASH"] = secrets_data["admin_password_hash"]
    app.config["NEW_ADMIN_PASSWORD"] = new_password  # shown once by the CLI, never stored plain

    db.init_app(app)
    from . import admin, api, auth, label

    app.register_blueprint(auth.bp)
    app.register_blueprint(label.bp)
    app.register_blueprint(api.bp)
    app.register_blueprint(admin.bp)
    admin.init_app(app)
    app.before_request(_check_csrf)
    app.jinja_env.globals["csrf_token"] = csrf_token

    @app.after_request
    def _headers(resp):
        resp.headers.setdefault("X-Content-Type-Options", "nosniff")
        resp.headers.setdefault("X-Frame-Options", "DENY")
        resp.headers.setdefault("Referrer-Policy", "no-referrer")  # sign-in links stay private
        resp.headers.setdefault(
            "Content-Security-Policy",
            "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'",
        )
        return resp

    @app.errorhandler(StoreError)
    def _store_error(exc: StoreError):
        if request.path.startswith(API_PREFIX):
            return jsonify(error=exc.code, message=str(exc)), exc.status
        return render_template("message.html", title="Sorry", message=str(exc)), exc.status

    @app.errorhandler(HTTPException)
    def _http_error(exc: HTTPException):
        if request.path.startswith(API_PREFIX):
            name = (exc.name or "error").lower().replace(" ", "_")
            return jsonify(error=name, message=exc.description), exc.code
        return render_template("message.html", title=exc.name, message=exc.description), exc.code

    return app
