"""Fingerprint of the fitter (not a test): a fixed set of short fits whose every output array is
hashed, so that a change meant to be structure-only can be shown to give the same numbers to the
bit (``--compare``), on scenes that need no imported data (the built-in walk).

    python benchmarks/fit_fingerprint.py --workdir runs/fingerprint --json fp.json
    python benchmarks/fit_fingerprint.py --workdir runs/fingerprint --json fp_new.json --compare fp.json

Scenes: ``smartmocap synth`` of the built-in walk on every rig (80 frames: three chunks, two
stitch levels), one at 60 fps written on the prior's grid (``output_rows: prior``), and one fit
initialized by the regressor alone (``init.method: regressor``). Each fit runs the default schedule. The
JSON holds, per scene, the SHA-256 of every array of ``result.npz`` and of every stage file,
the summary's energies, and the world-aligned errors (``eval/world.py``). ``--compare`` prints
every difference and exits 1 when there is one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import torch

from smartmocap import config
from smartmocap.eval.world import world_errors
from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
from smartmocap.fitting.fit import fit
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene

SCENES: tuple[tuple[str, str, dict, dict], ...] = (
    # (name, rig, synth overrides, fit overrides)
    ("phones", "phones", {}, {}),
    ("rich", "rich", {}, {}),
    ("drones", "drones", {}, {}),
    ("mono-static", "mono-static", {}, {}),
    ("mono-moving", "mono-moving", {}, {}),
    ("phones-60fps-prior-rows", "phones", {"fps": 60.0, "frames": 120}, {"output_rows": "prior"}),
    ("rich-regressor-init", "rich", {}, {"init.method": "regressor"}),
)


def digest(path: Path) -> dict[str, str]:
    """SHA-256 of each array of an ``.npz`` file (its bytes, dtype and shape)."""
    with np.load(path, allow_pickle=False) as z:
        out = {}
        for k in sorted(z.files):
            a = np.ascontiguousarray(z[k])
            h = hashlib.sha256(a.tobytes())
            h.update(f"{a.dtype}{a.shape}".encode())
            out[k] = h.hexdigest()[:16]
        return out


def run_scene(work: Path, name: str, rig: str, synth: dict, overrides: dict) -> dict:
    scene = work / name
    make_scene(SynthConfig(out=str(scene), rig=rig, frames=synth.get("frames", 80), fps=synth.get("fps", 30.0),
                           seed=7, overwrite=True))
    out = work / f"{name}_fit"
    cfg = config.load(FitConfig, DEFAULT_CONFIG_FILE,
                      overrides={"sequence": str(scene), "out": str(out), "overwrite": True, "progress": False,
                                 **overrides})
    fit(cfg)
    res = load_result(out / "result.npz")
    gt = dict(np.load(scene / "gt.npz"))
    summary = json.loads((out / "summary.json").read_text())
    rec = {"result": digest(out / "result.npz"),
           "stages": {p.name: digest(p) for p in sorted((out / "stages").glob("*.npz"))},
           "energies": [[r.get("name"), r.get("energy")] for r in summary.get("stages", [])],
           "init_method": summary.get("init", {}).get("method")}
    if len(res["frame_ids"]) == len(gt["frame_ids"]):
        e = world_errors(res, gt)
        rec["w_mpjpe_cm"] = float(e["w_mpjpe_cm"])
        rec["camera_position_cm"] = [float(x) for x in np.asarray(e["camera_position_cm"])]
    return rec


def compare(new: dict, old: dict) -> list[str]:
    diffs = []
    for scene in sorted(set(old) | set(new)):
        a, b = old.get(scene), new.get(scene)
        if a is None or b is None:
            diffs.append(f"{scene}: only in {'new' if a is None else 'old'}")
            continue
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                diffs.append(f"{scene}: {key} differs: {a.get(key)} -> {b.get(key)}")
    return diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, required=True, help="scenes and fits are written here")
    ap.add_argument("--json", type=Path, required=True, help="the fingerprint is written here")
    ap.add_argument("--compare", type=Path, default=None, help="an earlier fingerprint: print the differences")
    ap.add_argument("--scenes", nargs="*", default=None, help="a subset of the scenes, by name")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    args.workdir.mkdir(parents=True, exist_ok=True)
    fp = {}
    for name, rig, synth, overrides in SCENES:
        if args.scenes and name not in args.scenes:
            continue
        fp[name] = run_scene(args.workdir, name, rig, synth, overrides)
        print(f"{name}: W-MPJPE {fp[name].get('w_mpjpe_cm', float('nan')):.3f} cm, init {fp[name]['init_method']}",
              flush=True)
    args.json.write_text(json.dumps(fp, indent=1) + "\n")
    if args.compare is None:
        return 0
    old = json.loads(args.compare.read_text())
    if args.scenes:
        old = {k: v for k, v in old.items() if k in args.scenes}
    diffs = compare(fp, old)
    print("\n".join(diffs) if diffs else f"identical: {len(fp)} scenes, every array of every result and stage file")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
