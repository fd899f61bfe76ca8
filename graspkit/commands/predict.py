"""``graspkit predict MODEL IMAGE...``: grasp probabilities and ranked grasps per image;
``graspkit predict MODEL --live``: the same for a camera's frames as they come
(:func:`graspkit.deploy.live.run_live`). MODEL is a run folder or checkpoint, or a model file
of ``graspkit export`` (ONNX, TorchScript)."""

from __future__ import annotations

from graspkit.commands.options import add_dataclass_arguments, dataclass_from_args
from graspkit.deploy.config import LivePredictConfig


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "predict",
        help="grasp probabilities for image files, or live from a camera, from a run or an exported model",
        description="Loads RUN's best checkpoint (on the CPU by default, also for GPU-trained runs), or a "
        "model file of `graspkit export` (.onnx, TorchScript .pt), and prints P(grasp ranked first) and "
        "the ranked grasps for each image. With --live it reads a camera of the devices file instead, "
        "predicts on the newest frame only, and publishes /model/grasp_probabilities to the Foxglove live "
        "view (and with --out into an MCAP file beside the frames it saw).",
    )
    p.add_argument("run", metavar="MODEL", help="run folder, .pt checkpoint, or exported .onnx / TorchScript .pt")
    p.add_argument("images", nargs="*", help="image files (JPEG/PNG); none with --live")
    p.add_argument("--checkpoint", default="best", choices=["best", "last"], help="of a run folder")
    p.add_argument("--compute", default="cpu", metavar="DEVICE",
                   help="where the model runs: cpu (default) or cuda (torch; ONNX Runtime's CUDA provider)")
    p.add_argument("--json", action="store_true", help="print the results (or the live summary) as JSON")
    live = p.add_argument_group("live prediction (--live)")
    live.add_argument("--live", action="store_true", help="predict from a camera of the devices file")
    add_dataclass_arguments(live, LivePredictConfig, exclude=("status_interval_s",), flags={"camera": "--device"})
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from graspkit.cli import CLIError

    if args.live:
        if args.images:
            raise CLIError("give image files or --live, not both")
        return _live(args)
    if not args.images:
        raise CLIError("give one or more image files, or --live to predict from a camera")
    live_only = [o for o, v in (("--device", args.camera), ("--config", args.config), ("--out", args.out),
                                ("--seconds", args.seconds), ("--simulate", args.simulate)) if v]
    if live_only:
        hint = " (the model's device is --compute)" if "--device" in live_only else ""
        raise CLIError(f"{', '.join(live_only)}: only with --live{hint}")
    from augment.segment import object_box
    from dataset.trainer.predict import format_predictions, predict

    res = predict(args.run, args.images, checkpoint=args.checkpoint, device=args.compute, threads=args.threads,
                  find_box=object_box)
    print(json.dumps(res, indent=2) if args.json else format_predictions(res))
    return 0


def _live(args) -> int:
    import json
    import sys

    from acquisition.devices.base import DeviceError
    from acquisition.live import LiveError
    from graspkit.cli import CLIError
    from graspkit.deploy.live import run_live
    from graspkit.deploy.stats import format_summary

    cfg = dataclass_from_args(LivePredictConfig, args)

    def status(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    def view(url: str) -> None:
        print(f"live view: {url} (Foxglove: Open connection > Foxglove WebSocket; layout: "
              "docs/foxglove/grasp-probabilities-layout.json)", file=sys.stderr, flush=True)

    try:
        res = run_live(args.run, cfg, checkpoint=args.checkpoint, device=args.compute,
                       progress=None if args.json else status, on_view=view)
    except (DeviceError, LiveError) as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print(json.dumps({"model": res.model, "device": res.device, "out": str(res.out) if res.out else None,
                          **res.summary}, indent=2))
    else:
        print(f"{res.model} on {res.device} (stopped: {res.stopped})")
        print(format_summary(res.summary))
        if res.out is not None:
            print(f"wrote {res.out}")
    return 0
