"""The paper's metrics of a fit against the truth, or, without truth, how well the fit explains its keypoints.

  smartmocap evaluate runs/phones scenes/phones            # a fit folder and the scene folder
  smartmocap evaluate R/result.npz S/gt.npz --format csv --out metrics.csv
  smartmocap evaluate --batch runs/bench --format md --out table.md
  smartmocap evaluate runs/phones                          # no truth: residuals, jitter, foot skating

RESULT is a result.npz or the folder of a fit holding one. GT is this project's gt.npz (synthetic
scenes), the scene folder holding it, or any result.npz-schema file made from a dataset's ground
truth; it may hold camera_known (C,) bool to mark cameras without truth (left out of MCPE/MCOE).
The result may cover a subset of the truth's cameras and frames (matched by name and frame id).

With truth: MCPE, MCOE per camera and overall; MPE, MOE, RA-MPJPE, MPVPE, W-MPJPE, PA-MPJPE, the
alignment scale, jitter and foot skating (mean +- std). Truth and estimate are each put in the
ground frame of their own first evaluated frame, after the first --skip frames (default 10).

Without truth: per camera the reprojection residuals (px) of the detected keypoints (median, mean,
90th percentile, and per keypoint the median), over every frame, plus the fit's jitter and foot
skating. The keypoints come from the sequence folder (--sequence, else the `sequence` of the fit's
config.yaml or summary.json beside the result), or from the result's own kp2d_obs when no sequence
is found.

--batch DIR: every result.npz under DIR (any depth; stages/ folders ignored) is paired with the
truth found for it: gt.npz in the same folder, else gt.npz in the sequence folder named by the
config.yaml (fit) beside it. One row per pair (its path under DIR) and a mean row.

Definitions and conventions: docs/EVALUATION.md.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

HELP = "the paper's metrics of a fit against the truth, batch tables, or residuals without truth"


@dataclass
class EvaluateConfig:
    """Settings of ``smartmocap evaluate``."""

    result: str | None = None
    """The result.npz to evaluate, or the fit folder holding it."""
    truth: str | None = None
    """The truth: gt.npz, a scene folder holding it, or a result.npz-schema file; None: no-truth mode."""
    batch: str | None = None
    """Evaluate every result.npz under this folder against its truth (see --help)."""
    sequence: str | None = None
    """Sequence folder whose keypoints the no-truth mode reads; None: the fit's config.yaml."""
    skip: int = 10
    """Frames skipped at the start (the paper's 10); the next frame anchors the canonical frames."""
    static_cameras_only: bool = False
    """MCPE/MCOE over static cameras only (the paper's Table I leaves the moving camera out)."""
    body_model: str | None = None
    """Body model for RA-MPJPE, MPVPE and foot contacts; None: the fit's config.yaml, else standin."""
    format: Literal["md", "csv", "json"] = "md"
    """Output format."""
    out: str | None = None
    """Also write the output to this file."""
    overwrite: bool = False
    """Replace an existing --out file."""
    contact_speed: float = 0.6
    """A foot joint is in contact only when slower than this (m/s)."""
    contact_toe_height: float = 0.04
    """... and a toe joint less than this (m) above the resting toe level."""
    contact_ankle_height: float = 0.08
    """... and an ankle joint less than this (m) above the resting toe level."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config

    p.add_argument("result_arg", metavar="RESULT", nargs="?", help="result.npz or a fit folder")
    p.add_argument("truth_arg", metavar="GT", nargs="?", help="gt.npz, a scene folder, or a result.npz-schema truth")
    config.add_arguments(p, EvaluateConfig)
    field = config.add_field_argument
    field(p, EvaluateConfig, "batch", "--batch", metavar="DIR", show_default=False,
          help="evaluate every result.npz under DIR against its truth: gt.npz beside it, else gt.npz in the "
               "sequence folder of the config.yaml beside it")
    field(p, EvaluateConfig, "sequence", "--sequence", metavar="SEQ", show_default=False,
          help="sequence folder for the no-truth mode's keypoints (default: the fit's config.yaml)")
    field(p, EvaluateConfig, "skip", "--skip", help="frames skipped at the start (the paper's 10); the next one anchors "
                                                    "the canonical frames")
    field(p, EvaluateConfig, "static_cameras_only", "--static-cameras-only", const=True,
          help="MCPE/MCOE over static cameras only")
    field(p, EvaluateConfig, "body_model", "--body-model", show_default=False,
          help="body model: standin or a SMPL file/folder (default: the fit's config.yaml, else standin)")
    field(p, EvaluateConfig, "format", "--format", help="output format")
    field(p, EvaluateConfig, "out", "--out", metavar="FILE", show_default=False, help="also write the output here")
    field(p, EvaluateConfig, "overwrite", "--overwrite", const=True, help="replace an existing --out file")


# ---------------------------------------------------------------------------------------------
# Finding files
# ---------------------------------------------------------------------------------------------
def find_pairs(root: str | Path) -> list[tuple[str, Path, Path]]:
    """``(name, result.npz, truth)`` for every result.npz under ``root`` (sorted; ``stages/``
    folders skipped). The truth is gt.npz beside the result, else gt.npz in the sequence folder of
    the fit's config.yaml (``io.result_files.result_settings``). InputError when ``root`` has no result or a
    result has no truth."""
    from smartmocap.errors import InputError
    from smartmocap.io.result_files import result_settings

    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "batch folder not found")
    results = sorted(p for p in root.rglob("result.npz") if "stages" not in p.relative_to(root).parts[:-1])
    if not results:
        raise InputError(root, "no result.npz under this folder")
    pairs = []
    for r in results:
        truth = r.parent / "gt.npz"
        if not truth.is_file():
            seq = result_settings(r).get("sequence")
            truth = Path(seq) / "gt.npz" if seq else None
        if truth is None or not truth.is_file():
            raise InputError(r, "no truth found: no gt.npz beside it, and no gt.npz in the sequence folder "
                                "named by a config.yaml beside it")
        name = str(r.parent.relative_to(root)) if r.parent != root else "."
        pairs.append((name, r, truth))
    return pairs


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------
TRUTH_COLUMNS: list[tuple[str, str, int]] = [
    ("mcpe_cm", "MCPE (cm)", 2), ("mcoe_rad", "MCOE (rad)", 3), ("mpe_cm", "MPE (cm)", 2),
    ("moe_rad", "MOE (rad)", 3), ("ra_mpjpe_cm", "RA-MPJPE (cm)", 2), ("mpvpe_cm", "MPVPE (cm)", 2),
    ("w_mpjpe_cm", "W-MPJPE (cm)", 2), ("pa_mpjpe_cm", "PA-MPJPE (cm)", 2), ("scale", "scale", 3),
    ("jitter_m_s3", "jitter (m/s^3)", 1), ("foot_skate_cm_s", "foot skate (cm/s)", 2),
]
"""(key, header, decimals) of the metric columns, in the paper's order, then the peers'."""

FIT_COLUMNS: list[tuple[str, str, int]] = [
    ("points", "points", 0), ("median_px", "median (px)", 2), ("mean_px", "mean (px)", 2), ("p90_px", "p90 (px)", 2),
    ("jitter_m_s3", "jitter (m/s^3)", 1), ("foot_skate_cm_s", "foot skate (cm/s)", 2),
    ("foot_contact_fraction", "contact", 2),
]
"""Columns of the no-truth table."""


def _is_stat(v: Any) -> bool:
    return isinstance(v, dict) and "mean" in v


def _num(v: Any, digits: int) -> str:
    if v is None:
        return ""
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return f"{float(v):.{digits}f}"


def _md_cell(v: Any, digits: int) -> str:
    if _is_stat(v):
        if v["mean"] is None:
            return "–"
        return f"{v['mean']:.{digits}f} ± {v['std']:.{digits}f}" if v["n"] > 1 else f"{v['mean']:.{digits}f}"
    return "–" if v is None else _num(v, digits)


def render_md(lead: list[tuple[str, str]], columns: list[tuple[str, str, int]], rows: list[dict]) -> str:
    """A markdown table: ``lead`` (key, header) text columns, then metric ``columns``; ``rows``
    map keys to text, numbers or :func:`smartmocap.eval.metrics.mean_std` records; a key the row
    lacks is an empty cell, a None value (or a record without values) is "–"."""
    head = [h for _, h in lead] + [h for _, h, _ in columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [str(r.get(k, "")) for k, _ in lead] + [_md_cell(r[k], d) if k in r else "" for k, _, d in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(lead: list[str], columns: list[tuple[str, str, int]], rows: list[dict]) -> str:
    """CSV: the ``lead`` text columns, then per metric ``key`` and (for mean +- std records)
    ``key_std``; empty where a value does not apply. Full precision."""
    stat_keys = {k for k, _, _ in columns if any(_is_stat(r.get(k)) for r in rows)}
    head = list(lead)
    for k, _, _ in columns:
        head += [k, k + "_std"] if k in stat_keys else [k]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        line = [r.get(k, "") for k in lead]
        for k, _, _ in columns:
            v = r.get(k)
            if k in stat_keys:
                m, s = (v["mean"], v["std"]) if _is_stat(v) else (None, None)
                line += ["" if m is None else repr(m), "" if s is None else repr(s)]
            else:
                line.append("" if v is None else repr(v) if isinstance(v, float) else v)
        w.writerow(line)
    return buf.getvalue()


def truth_rows(ev: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per camera (MCPE, MCOE; "–" where the camera is not evaluated) and an overall row."""
    rows = []
    for name, cam in ev["cameras"].items():
        ok = cam["evaluated"]
        rows.append({"row": name, "moving": "moving" if cam["moving"] else "static",
                     "mcpe_cm": cam["mcpe_cm"] if ok else None, "mcoe_rad": cam["mcoe_rad"] if ok else None})
    rows.append({"row": "overall", "moving": "", **ev["overall"]})
    return rows


def batch_rows(evs: list[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per pair (its overall metrics) and a ``mean`` row: the mean over pairs of each
    metric's mean, with the std over pairs."""
    from smartmocap.eval.metrics import mean_std

    rows = [{"row": name, **ev["overall"]} for name, ev in evs]
    mean: dict[str, Any] = {"row": "mean"}
    for key, _, _ in TRUTH_COLUMNS:
        vals = [r.get(key) for r in rows]
        vals = [v["mean"] if _is_stat(v) else v for v in vals]
        mean[key] = mean_std([v for v in vals if v is not None])
    return rows + [mean]


def fit_rows(ev: dict[str, Any]) -> list[dict[str, Any]]:
    """No-truth rows: per camera residuals, then the overall row with jitter and foot skating."""
    rows = [{"row": n, "moving": "moving" if c["moving"] else "static", **{k: c[k] for k in ("points", "median_px",
             "mean_px", "p90_px")}} for n, c in ev["cameras"].items()]
    rows.append({"row": "overall", "moving": "", **ev["overall"]})
    return rows


def keypoint_rows(ev: dict[str, Any]) -> list[dict[str, Any]]:
    """Per keypoint, the median residual (px) in each camera (columns named by camera)."""
    names: list[str] = []
    for c in ev["cameras"].values():
        names += [k for k in c["per_keypoint_median_px"] if k not in names]
    return [{"keypoint": k, **{n: c["per_keypoint_median_px"].get(k) for n, c in ev["cameras"].items()}}
            for k in names]


def _frames_line(ev: dict[str, Any]) -> str:
    f = ev["frames"]
    first = "" if f["first_frame_id"] is None else f", from frame id {f['first_frame_id']}"
    return (f"frames: {f['evaluated']} of {f['total']} evaluated (first {f['skipped']} skipped{first}); "
            f"fps {ev['fps']:g}; body model: {ev['body_model']}")


def render_truth(ev: dict[str, Any], fmt: str) -> str:
    """One evaluation against the truth as md, csv or json text."""
    if fmt == "json":
        return json.dumps(ev, indent=2) + "\n"
    rows = truth_rows(ev)
    if fmt == "csv":
        return render_csv(["row", "moving"], TRUTH_COLUMNS, rows)
    o = ev["overall"]
    head = [f"result: {ev.get('result', '')}  ", f"truth: {ev.get('truth', '')}  ", _frames_line(ev)
            + ("; MCPE/MCOE over static cameras only" if ev.get("static_cameras_only") else ""), ""]
    foot = (f"\nThe truth's own jitter: {_md_cell(o['jitter_true_m_s3'], 1)} m/s^3, foot skate: "
            f"{_md_cell(o['foot_skate_true_cm_s'], 2)} cm/s.\n")
    return "\n".join(head) + "\n" + render_md([("row", "camera"), ("moving", "type")], TRUTH_COLUMNS, rows) + foot


def render_batch(evs: list[tuple[str, dict[str, Any]]], fmt: str) -> str:
    """Many evaluations as one table (md, csv) or a JSON document ``{"pairs": [...], "mean": {...}}``."""
    rows = batch_rows(evs)
    if fmt == "json":
        return json.dumps({"pairs": [{"name": n, **ev} for n, ev in evs], "mean": rows[-1]}, indent=2) + "\n"
    if fmt == "csv":
        return render_csv(["row"], TRUTH_COLUMNS, rows)
    skips = sorted({ev["frames"]["skipped"] for _, ev in evs})
    head = f"{len(evs)} result/truth pairs; first {', '.join(map(str, skips))} frames skipped; " \
           f"mean ± std over frames per pair, over pairs in the mean row\n\n"
    return head + render_md([("row", "result")], TRUTH_COLUMNS, rows)


def render_fit(ev: dict[str, Any], fmt: str) -> str:
    """A no-truth evaluation: md (two tables), csv (one long table: keypoint ``all`` rows are the
    per-camera summaries, the others each keypoint's median) or json."""
    if fmt == "json":
        return json.dumps(ev, indent=2) + "\n"
    rows = fit_rows(ev)
    if fmt == "csv":
        long = []
        for r in rows:
            long.append({**r, "camera": r["row"], "keypoint": "all"})
            if r["row"] in ev["cameras"]:
                long += [{"camera": r["row"], "keypoint": k, "moving": r["moving"], "median_px": v}
                         for k, v in ev["cameras"][r["row"]]["per_keypoint_median_px"].items()]
        return render_csv(["camera", "keypoint", "moving"], FIT_COLUMNS, long)
    cams = list(ev["cameras"])
    head = [f"result: {ev.get('result', '')}  ", f"observations: {ev.get('observations', '')}  ", _frames_line(ev),
            "", "Reprojection residuals of the detected keypoints over every frame; jitter and foot skating "
            "of the fit over the evaluated frames.", ""]
    kp = render_md([("keypoint", "keypoint")], [(n, f"{n} (px)", 2) for n in cams], keypoint_rows(ev))
    return ("\n".join(head) + "\n" + render_md([("row", "camera"), ("moving", "type")], FIT_COLUMNS, rows)
            + "\nMedian residual per keypoint:\n\n" + kp)


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------
def _subset_sequence(seq, est: dict[str, Any], result_path: Path):
    """The sequence's observations ``(C, T, K, 3)`` and ``dist (C, 5)`` for the result's cameras and
    frames; InputError naming the sequence when they do not match."""
    import numpy as np

    from smartmocap.errors import InputError

    names = [str(n) for n in est["camera_names"]]
    missing = [n for n in names if n not in seq.camera_names]
    if missing:
        raise InputError(seq.root, f"camera(s) {missing} of {result_path} are not in this sequence "
                                   f"(its cameras: {seq.camera_names})")
    where = {int(f): i for i, f in enumerate(seq.frame_ids)}
    absent = [int(f) for f in est["frame_ids"] if int(f) not in where]
    if absent:
        raise InputError(seq.root, f"frame id(s) {absent[:5]} of {result_path} are not in this sequence")
    K = est["keypoints3d"].shape[1]
    if seq.keypoint_format.num_keypoints != K:
        raise InputError(seq.root, f"{seq.keypoint_format.num_keypoints} keypoints ({seq.keypoint_format.name}) "
                                   f"but {result_path} has {K}")
    cams = [seq.camera_names.index(n) for n in names]
    frames = [where[int(f)] for f in est["frame_ids"]]
    obs = seq.kp2d_obs[cams][:, frames]
    dist = np.stack([seq.cameras[n].dist5 for n in names])
    return obs, dist


def _contact_rule(cfg: EvaluateConfig):
    from smartmocap.data.amass import FloorConfig

    return FloorConfig(contact_speed=cfg.contact_speed, contact_toe_height=cfg.contact_toe_height,
                       contact_ankle_height=cfg.contact_ankle_height)


def _check(cfg: EvaluateConfig) -> None:
    from smartmocap.errors import InputError

    if cfg.batch and (cfg.result or cfg.truth):
        raise InputError(None, "give either RESULT [GT] or --batch DIR, not both")
    if not cfg.batch and not cfg.result:
        raise InputError(None, "nothing to evaluate: give RESULT [GT] or --batch DIR")
    if cfg.skip < 0:
        raise InputError(None, f"--skip must be >= 0, got {cfg.skip}")
    if cfg.out and Path(cfg.out).exists() and not cfg.overwrite:
        raise InputError(cfg.out, "already exists (pass --overwrite to replace it)")


class _Models:
    """Body models by spec, loaded once."""

    def __init__(self):
        self.cache: dict[str, Any] = {}

    def get(self, spec: str):
        from smartmocap.body.model import load_body_model

        if spec not in self.cache:
            self.cache[spec] = load_body_model(spec)
        return self.cache[spec]


def run(args: argparse.Namespace) -> int:
    import sys

    from smartmocap import config
    from smartmocap.errors import InputError
    from smartmocap.eval import metrics as M
    from smartmocap.io.result_files import result_file, result_settings, truth_file
    from smartmocap.io.results import load_result

    cfg: EvaluateConfig = config.resolve(args, implied={"result": args.result_arg, "truth": args.truth_arg})
    _check(cfg)
    rule = _contact_rule(cfg)
    models = _Models()

    def body_spec(result_path: Path) -> str:
        return cfg.body_model or result_settings(result_path).get("body_model") or "standin"

    if cfg.batch:
        # read and check everything before computing anything
        loaded = []
        for name, rp, tp in find_pairs(cfg.batch):
            est, gt = load_result(rp), load_result(tp)
            M.check_skip(cfg.skip, len(est["frame_ids"]), rp)
            loaded.append((name, rp, tp, est, M.match_truth(est, gt, rp, tp), models.get(body_spec(rp))))
        evs = []
        for name, rp, tp, est, gt, bm in loaded:
            ev = M.evaluate(est, gt, bm, cfg.skip, cfg.static_cameras_only, rule)
            evs.append((name, {"result": str(rp), "truth": str(tp), **ev}))
        text = render_batch(evs, cfg.format)
    elif cfg.truth:
        rp, tp = result_file(cfg.result), truth_file(cfg.truth)
        est, gt = load_result(rp), load_result(tp)
        gt = M.match_truth(est, gt, rp, tp)
        M.check_skip(cfg.skip, len(est["frame_ids"]), rp)
        ev = M.evaluate(est, gt, models.get(body_spec(rp)), cfg.skip, cfg.static_cameras_only, rule)
        text = render_truth({"result": str(rp), "truth": str(tp), **ev}, cfg.format)
    else:
        from smartmocap.io.formats import format_for_count, get_format
        from smartmocap.io.sequence import load_sequence

        rp = result_file(cfg.result)
        est = load_result(rp)
        settings = result_settings(rp)
        seq_path = cfg.sequence or settings.get("sequence")
        if cfg.sequence and not Path(cfg.sequence).is_dir():
            raise InputError(cfg.sequence, "sequence folder not found")
        dist = None
        if seq_path and Path(seq_path).is_dir():
            seq = load_sequence(seq_path)
            obs, dist = _subset_sequence(seq, est, rp)
            kp_names = list(seq.keypoint_format.names)
            source = f"sequence {seq.root}"
            if (Path(seq_path) / "gt.npz").is_file():
                print(f"note: {Path(seq_path) / 'gt.npz'} holds the truth; pass it as GT for the paper's metrics",
                      file=sys.stderr)
        elif "kp2d_obs" in est:
            obs = est["kp2d_obs"]
            fmt = str(est["keypoint_format"]) if "keypoint_format" in est else None
            try:
                kf = get_format(fmt) if fmt else format_for_count(obs.shape[2])
            except ValueError as e:
                raise InputError(rp, str(e)) from None
            kp_names = list(kf.names)
            source = f"kp2d_obs of {rp}"
        else:
            where = f"the sequence {seq_path} named by the fit's config.yaml is not a folder" if seq_path else \
                "no --sequence given and no config.yaml beside it names one"
            raise InputError(rp, f"no keypoints to compare with: {where}, and the result holds no kp2d_obs")
        ev = M.evaluate_fit(est, obs, kp_names, models.get(body_spec(rp)), cfg.skip,
                            kp2d_pred=est.get("kp2d_pred"), dist=dist, contact_rule=rule)
        text = render_fit({"result": str(rp), "observations": source, **ev}, cfg.format)

    sys.stdout.write(text)
    if cfg.out:
        out = Path(cfg.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        print(f"wrote {out}", file=sys.stderr)
    return 0
