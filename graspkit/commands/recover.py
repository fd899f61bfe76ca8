"""`graspkit recover FILE`: rebuild a truncated trial into a valid, indexed MCAP."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("recover", help="rebuild a truncated (crashed) trial MCAP",
                       description="Rewrite a trial file whose recorder was killed into a valid, "
                       "indexed MCAP with every complete chunk (read in file order).")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="where to write (default FILE.recovered.mcap)")
    p.add_argument("--in-place", action="store_true", help="replace FILE with the rebuilt file")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from acquisition.recover import recover

    r = recover(args.file, args.output, in_place=args.in_place)
    state = "was truncated" if r.truncated else "was complete"
    print(f"{r.source} {state} ({r.reason}); wrote {r.output}: {r.messages} messages from {r.chunks} "
          f"chunks ({r.bad_chunks} damaged skipped), {r.metadata} metadata, {r.attachments} attachments")
    return 0
