"""``graspkit label``: run a ranking study (init, add-labeller, serve, export)."""

from __future__ import annotations

import argparse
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
    sp.add_argument("--admin-password", help="set the admin page password (default: generated once, printed)")
    sp.add_argument("--repeat-fraction", type=float, default=None, help="share of photos repeated (0.05)")
    sp.add_argument("--undo-window", type=float, default=None, help="seconds an undo stays possible (30)")
    sp.set_defaults(func=_init)

    sp = sub.add_parser("add-labeller", help="add a labeller and print their personal sign-in link")
    common(sp)
    sp.add_argument("name", help="labeller's name (a new link for an existing name voids the old link)")
    sp.add_argument("--base-url", default="http://127.0.0.1:8000", help="where labellers reach the server")
    sp.set_defaults(func=_add_labeller)

    sp = sub.add_parser("serve", help="serve the app with waitress")
    common(sp, db_required=False)
    sp.add_argument("--host", default="127.0.0.1", help="interface (0.0.0.0 for the whole network)")
    sp.add_argument("--port", type=int, default=8000)
    sp.add_argument("--threads", type=int, default=8)
    sp.add_argument("--admin-password", help="set a new admin page password before serving")
    sp.add_argument("--synchronous", choices=["FULL", "NORMAL"], default="FULL", type=str.upper,
                    help="SQLite sync per commit: FULL survives power loss, NORMAL only a crash (faster)")
    sp.add_argument("--demo", nargs="?", const=DEMO_OUT, default=None, metavar="DEMO_OUT",
                    help=f"serve the demo's database (<DEMO_OUT>/labels.sqlite, default {DEMO_OUT}/)")
    sp.set_defaults(func=_serve)

    sp = sub.add_parser("export", help="write every ranking to Parquet or CSV")
    common(sp)
    sp.add_argument("--out", required=True, type=Path, help="rankings.parquet or rankings.csv")
    sp.set_defaults(func=_export)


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
    tax, new_pw = init_study(args.db, tax, settings, _instance(args), args.admin_password)
    print(f"study database: {args.db} (grasps: {', '.join(tax.ids)})")
    if args.images:
        print(import_images(args.db, args.images).summary())
    if new_pw:
        print(f"admin password (shown once; kept only as a hash in {_instance(args)}): {new_pw}")
    elif args.admin_password:
        print("admin password set")
    return 0


def _add_labeller(args) -> int:
    from labelling_app.study import add_labeller_info

    info = add_labeller_info(args.db, args.name, args.base_url)
    if not info["created"]:
        print(f"note: {info['name']} already existed; their old link no longer works")
    print(info["url"])
    return 0


def _serve(args) -> int:
    from labelling_app.server import serve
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
    if args.admin_password:
        cfg["ADMIN_PASSWORD"] = args.admin_password
    app = make_app(args.db, _instance(args), **cfg)
    if app.config.get("NEW_ADMIN_PASSWORD"):
        print(f"admin password (shown once): {app.config['NEW_ADMIN_PASSWORD']}")
    elif not args.admin_password:
        print("admin page password: the one `label init` printed (replace it with --admin-password)")

    def ready(base_url: str) -> None:
        if args.demo is not None:
            info = add_labeller_info(args.db, "Demo Visitor", base_url)
            print(f"try it as a labeller: {info['url']}", flush=True)

    serve(app, host=args.host, port=args.port, threads=args.threads, on_ready=ready)
    return 0


def _export(args) -> int:
    from labelling_app.export import export_rankings

    n = export_rankings(args.db, args.out)
    print(f"wrote {n} ranking(s) to {args.out}")
    return 0
