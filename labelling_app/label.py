"""The labeller's page: one photo, the grasp cards, Submit. The page itself is a shell; it
drives the JSON API (``api.py``) exactly like the Python client does."""

from __future__ import annotations

from flask import Blueprint, g, redirect, render_template, url_for

from .auth import login_required

bp = Blueprint("label", __name__)


@bp.route("/")
def home():
    if g.labeller is not None:
        return redirect(url_for("label.index"))
    return render_template(
        "message.html",
        title="Grasp ranking study",
        message="Open the personal sign-in link the study admin sent you to start labelling.",
    )


@bp.route("/label")
@login_required
def index():
    return render_template("label.html", labeller=g.labeller)
