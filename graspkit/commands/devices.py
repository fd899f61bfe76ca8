"""``graspkit devices``: list attached webcams, GoPros and MYOs; check the configured ones."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "devices",
        help="list attached cameras/armbands and check the devices file",
        description="Scan for webcams, GoPros (USB or Wi-Fi) and MYO armbands (BLE), and check "
        "the eye, hand and myo devices of a devices file (open each, get a frame / a status reply / "
        "an EMG packet); devices with simulate = true are skipped. "
        "Exit status 1 when a configured device fails.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--config", "-c", help="devices file (TOML); default ./devices.toml if present")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--no-scan", action="store_true", help="only check the configured devices")
    p.add_argument("--ble-timeout", type=float, default=4.0, help="seconds to scan for MYOs")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from acquisition.config import load_config
    from acquisition.discovery import format_report, run_discovery

    path = args.config
    if path is None and Path("devices.toml").is_file():
        path = "devices.toml"
    config = load_config(path) if path else None
    report = run_discovery(config, scan=not args.no_scan, ble_timeout_s=args.ble_timeout,
                           devices_file=str(path) if path else None)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, default=str))
    else:
        print(format_report(report))
    return 0 if report.all_ok else 1
