"""``graspkit label``: run a ranking study (init, add-labeller, list-labellers, serve, export).

The admin password never travels on the command line (every account on the machine sees
it in the process list): ``--admin-password-file``, ``--admin-password-prompt`` or the
``GRASPKIT_ADMIN_PASSWORD`` environment variable; ``--admin-password`` is refused.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEMO_OUT = "demo_out"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "label",
        help="run the grasp-ranking labelling app (import photos, invite labellers, serve, export)",
        description="Collect grasp rankings from labellers in a browser. See docs/labelling.md.",
    )
    sub = p.add_subparsers(dest="label_command", metavar="ACTION", required=True)

    def common(sp, db_required=True):
        sp.add_argument("--db", required=db_required, type=Path, help="the study's SQLite file")
        sp.add_argument("--instance", type=Path, default=None,
                        help="folder for secrets (default: <db name>-instance/ beside the db)")

    sp = sub.add_parser("init", help="create the study database and import photos (idempotent)")
    common(sp)
    sp.add_argument("--images", help="recorded sessions folder (trial .mcap files) or a folder of photos")
    sp.add_argument("--taxonomy", type=Path, help="grasp list (JSON or one id per line); default: the 5 grasps")
    _password_options(sp, "set the admin page password (default: generated once, written to "
                          "<instance>/admin-password.txt, mode 600)")
    from labelling_app.store import StudySettings

    from .options import field_default

    sp.add_argument("--repeat-fraction", type=float, default=None,
                    help=f"share of photos repeated ({field_default(StudySettings, 'repeat_fraction'):g})")
    sp.add_argument("--undo-window", type=float, default=None,
                    help=f"seconds an undo stays possible ({field_default(StudySettings, 'undo_window_s'):g})")
    sp.set_defaults(func=_init)

    sp = sub.add_parser("add-labeller", help="add a labeller and print their personal sign-in link")
    common(sp)
    sp.add_argument("name", help="labeller's name (any script; an existing name is refused without --reissue)")
    sp.add_argument("--base-url", default="http://127.0.0.1:8000", help="where labellers reach the server")
    sp.add_argument("--reissue", action="store_true",
                    help="give an existing labeller (name or id) a new link; the old link and their sessions end")
    sp.set_defaults(func=_add_labeller)

    sp = sub.add_parser("list-labellers", help="list the labellers: id, name, progress")
    common(sp)
    sp.set_defaults(func=_list_labellers)

    sp = sub.add_parser("serve", help="serve the app with waitress")
    common(sp, db_required=False)
    sp.add_argument("--host", default="127.0.0.1", help="interface (0.0.0.0 for the whole network)")
    sp.add_argument("--port", type=int, default=8000)
    sp.add_argument("--threads", type=int, default=8)
    _password_options(sp, "set a new admin page password before serving")
    sp.add_argument("--connection-limit", type=int, default=None,
                    help="open connections in all (500; a browser uses up to 6)")
    sp.add_argument("--per-address-limit", type=int, default=None,
                    help="open connections from one address (100; 0: no cap)")
    sp.add_argument("--request-timeout", type=int, default=None,
                    help="seconds a request may take to arrive whole before the connection is closed (20)")
    sp.add_argument("--trusted-proxy", default=None, metavar="ADDR",
                    help="address of a reverse proxy in front: believe its X-Forwarded-For/-Proto")
    sp.add_argument("--synchronous", choices=["FULL", "NORMAL"], default="FULL", type=str.upper,
                    help="SQLite sync per commit: FULL survives power loss, NORMAL only a crash (faster)")
    sp.add_argument("--demo", nargs="?", const=DEMO_OUT, default=None, metavar="DEMO_OUT",
                    help=f"serve the demo's database (<DEMO_OUT>/labels.sqlite, default {DEMO_OUT}/)")
    sp.set_defaults(func=_serve)

    sp = sub.add_parser("export", help="write every ranking to Parquet or CSV")
    common(sp)
    sp.add_argument("--out", required=True, type=Path, help="rankings.parquet or rankings.csv")
    sp.set_defaults(func=_export)


def _password_options(sp, help_text: str) -> None:
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--admin-password-file", type=Path, metavar="FILE",
                   help=help_text + ": the first line of FILE (or set GRASPKIT_ADMIN_PASSWORD)")
    g.add_argument("--admin-password-prompt", action="store_true", help=help_text + ": ask for it")
    # refused with a message, not unknown: a command line is visible to every account
    g.add_argument("--admin-password", help=argparse.SUPPRESS)


def _admin_password(args) -> str | None:
    from labelling_app.instance_secrets import PASSWORD_ENV, admin_password_from

    if args.admin_password is not None:
        raise ValueError("--admin-password is not accepted: a password on the command line is visible to every "
                         "account on this machine (ps) and stays in shell history. Use --admin-password-file FILE, "
                         f"--admin-password-prompt, or the {PASSWORD_ENV} environment variable")
    return admin_password_from(args.admin_password_file, args.admin_password_prompt)


def _instance(args: argparse.Namespace) -> Path:
    from labelling_app.study import default_instance_path

    return args.instance or default_instance_path(args.db)


def _init(args) -> int:
    from dataset.taxonomy import Taxonomy
    from labelling_app.importer import import_images
    from labelling_app.store import StudySettings
    from labelling_app.study import init_study

    settings = None
    if args.repeat_fraction is not None or args.undo_window is not None:
        base = StudySettings()
        settings = StudySettings(
            repeat_fraction=base.repeat_fraction if args.repeat_fraction is None else args.repeat_fraction,
            undo_window_s=base.undo_window_s if args.undo_window is None else args.undo_window,
        )
    tax = Taxonomy.load(args.taxonomy) if args.taxonomy else None
    password = _admin_password(args)
    tax, new_pw = init_study(args.db, tax, settings, _instance(args), password)
    print(f"study database: {args.db} (grasps: {', '.join(tax.ids)})")
    if args.images:
        print(import_images(args.db, args.images).summary())
    if new_pw:
        print(_generated_note(_instance(args)))
    elif password:
        print("admin password set")
    return 0


def _generated_note(instance: Path) -> str:
    from labelling_app.instance_secrets import generated_password_path

    return (f"admin password generated and written to {generated_password_path(instance)} (mode 600; it is "
            "shown nowhere else). Read it there; replace it with --admin-password-file or --admin-password-prompt")


def _add_labeller(args) -> int:
    from labelling_app.study import add_labeller_info

    info = add_labeller_info(args.db, args.name, args.base_url, reissue=args.reissue)
    if info["created"]:
        print(f"added {info['name']} (id {info['labeller_id']}); their sign-in link (send it privately):")
    else:
        print(f"new link for {info['name']} (id {info['labeller_id']}); their old link and sessions no longer work:")
    print(info["url"])
    return 0


def _list_labellers(args) -> int:
    from labelling_app.study import list_labellers

    rows = list_labellers(args.db)
    for r in rows:
        print(f"{r['labeller_id']}\t{r['name']}\t{r['done']} of {r['total']}")
    if not rows:
        print("no labellers yet: graspkit label add-labeller --db ... NAME")
    return 0


def _serve(args) -> int:
    from labelling_app.server import ServerLimits, serve
    from labelling_app.study import add_labeller_info, make_app

    if args.demo is not None:
        args.db = Path(args.demo) / "labels.sqlite"
        if not args.db.exists():
            raise FileNotFoundError(f"{args.db} does not exist; run `graspkit demo --out {args.demo}` first")
    if args.db is None:
        raise ValueError("give --db PATH (the study database) or --demo")
    if not args.db.exists():
        raise FileNotFoundError(f"{args.db} does not exist; run `graspkit label init --db {args.db}` first")
    cfg = {"SQLITE_SYNCHRONOUS": args.synchronous}
    password = _admin_password(args)
    if password:
        cfg["ADMIN_PASSWORD"] = password
    limits = ServerLimits(**{k: v for k, v in (("connection_limit", args.connection_limit),
                                                ("per_address_limit", args.per_address_limit),
                                                ("request_timeout_s", args.request_timeout)) if v is not None})
    app = make_app(args.db, _instance(args), **cfg)
    for note in app.config.get("STARTUP_NOTES") or []:
        print(f"warning: {note}", file=sys.stderr)
    if app.config.get("NEW_ADMIN_PASSWORD_FILE"):
        print(_generated_note(_instance(args)))
    elif not password:
        print("admin page password: the one set before (a generated one is in <instance>/admin-password.txt)")

    def ready(base_url: str) -> None:
        if args.demo is not None:
            info = add_labeller_info(args.db, "Demo Visitor", base_url, reissue=_has_labeller(args.db, "Demo Visitor"))
            print(f"try it as a labeller: {info['url']}", flush=True)

    serve(app, host=args.host, port=args.port, threads=args.threads, on_ready=ready, limits=limits,
          trusted_proxy=args.trusted_proxy)
    return 0


def _has_labeller(db: Path, name: str) -> bool:
    from labelling_app.study import list_labellers

    return any(r["name"] == name for r in list_labellers(db))


def _export(args) -> int:
    from labelling_app.export import export_rankings

    n = export_rankings(args.db, args.out)
    print(f"wrote {n} ranking(s) to {args.out}")
    return 0
