"""`searchlight models fetch mobilenet-ssd`: download the paper's Caffe model, checked, where online."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import urllib.request
from pathlib import Path

from drone_agent.errors import StartupError

# The MD5 sums are the ones published alongside these files; the sha256 of what was checked is then
# written next to them, and the detector verifies it at every load.
MOBILENET_SSD = {
    "MobileNetSSD_deploy.prototxt": (
        "https://raw.githubusercontent.com/chuanqi305/MobileNet-SSD/master/voc/MobileNetSSD_deploy.prototxt",
        "aa2a13fe1fba2c3b7e067067a6749e7e",
    ),
    "MobileNetSSD_deploy.caffemodel": (
        "https://raw.githubusercontent.com/PINTO0309/MobileNet-SSD-RealSense/master/caffemodel/MobileNetSSD/"
        "MobileNetSSD_deploy.caffemodel",
        "8bed6fa43361685f4c78f1c084be7775",
    ),
}


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    f = sub.add_parser("fetch", help="download a model that is not shipped with Searchlight")
    f.add_argument("model", choices=["mobilenet-ssd"])
    f.add_argument("--dest", type=Path, help="folder (default: the models folder's mobilenet-ssd/)")
    f.add_argument("--timeout", type=float, default=30.0, help="seconds per download")


def fetch(dest: Path, timeout: float) -> dict[str, str]:
    dest.mkdir(parents=True, exist_ok=True)
    sums: dict[str, str] = {}
    for name, (url, md5) in MOBILENET_SSD.items():
        target = dest / name
        try:
            with urllib.request.urlopen(url, timeout=timeout) as r:
                data = r.read()
        except OSError as e:
            raise StartupError(
                f"cannot download {name} ({e}); offline? copy {name} into {dest} by hand "
                f"(MD5 {md5}) and run this again"
            ) from e
        got = hashlib.md5(data).hexdigest()  # the published checksum is an MD5
        if got != md5:
            raise StartupError(f"{name} from {url}: MD5 {got}, expected {md5}; not saved")
        target.write_bytes(data)
        sums[name] = hashlib.sha256(data).hexdigest()
        print(f"{target}: sha256 {sums[name]}", file=sys.stderr)
    (dest / "sha256.json").write_text(json.dumps(sums, indent=2) + "\n")
    return sums


def run(args: argparse.Namespace) -> int:
    from drone_agent.vision.detectors.caffe_ssd import mobilenet_ssd_dir

    fetch(args.dest or mobilenet_ssd_dir(), args.timeout)
    return 0
