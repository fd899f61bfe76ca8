"""Sign-in by personal link: ``/s/<token>`` checks the token's hash and starts a session.

The session remembers the labeller and a fingerprint of their token hash, so issuing a new
link (``graspkit label add-labeller`` again) signs out every device using the old one.
"""

from __future__ import annotations

import functools

from flask import Blueprint, abort, g, redirect, render_template, request, session, url_for

from . import store
from .db import get_db, transaction

bp = Blueprint("auth", __name__)


def _fingerprint(token_hash: str) -> str:
    return token_hash[:16]


@bp.before_app_request
def load_logged_in_labeller() -> None:
    g.labeller = None
    pk = session.get("lab")
    if pk is None:
        return
    lab = store.labeller_by_pk(get_db(), pk)
    if lab is None or session.get("tok") != _fingerprint(lab.token_hash):
        session.pop("lab", None)
        session.pop("tok", None)
        g.stale_session = True
        return
    g.labeller = lab


def login_required(view):
    """Pages redirect to a help page; the API answers 401 (with a reason)."""

    @functools.wraps(view)
    def wrapped(**kwargs):
        if g.labeller is None:
            reason = (
                "your sign-in link was replaced; use the new link you were sent"
                if g.get("stale_session")
                else "not signed in; open your personal sign-in link first"
            )
            if request.path.startswith("/api/"):
                abort(401, description=reason)
            return render_template("message.html", title="Please sign in", message=reason), 401
        return view(**kwargs)

    return wrapped


@bp.route("/s/<token>")
def sign_in(token: str):
    conn = get_db()
    lab = store.labeller_by_token(conn, token)
    if lab is None:
        return render_template(
            "message.html",
            title="Link not valid",
            message="This sign-in link is not valid (it may have been replaced by a newer one). "
            "Ask the study admin for your current link.",
        ), 403
    session.clear()
    session.permanent = True
    session["lab"] = lab.pk
    session["tok"] = _fingerprint(lab.token_hash)
    with transaction(conn):
        store.log_event(conn, "signed_in", lab.pk, None, user_agent=request.user_agent.string[:200])
    return redirect(url_for("label.index"))


@bp.route("/logout", methods=["POST"])
def logout():
    session.clear()
    return render_template("message.html", title="Signed out",
                           message="You are signed out. Your link signs you in again."), 200
