"""Import both Bandai-Namco-Research-Motiondataset BVH sets onto the body model (no make needed).

    python scripts/import_bandai.py --repo PATH/Bandai-Namco-Research-Motiondataset --out data/ --workers 4

PATH is a clone of https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset
(CC BY-NC 4.0: read its LICENSE). Its BVH files are searched recursively under

    dataset/Bandai-Namco-Research-Motiondataset-1/data/  ->  <out>/bandai_processed/
    dataset/Bandai-Namco-Research-Motiondataset-2/data/  ->  <out>/bandai2_processed/

and retargeted with the bandai joint mapping (dataset 2's skeleton has dataset 1's joints and
offsets) by smartmocap.data.bvh_import.import_bvh, the library function behind
``smartmocap import-bvh``; each output folder gets its clips, import_report.csv and config.yaml.
Both folders are checked before any fitting. An interrupted run continues with --resume.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DATASETS: tuple[tuple[str, str], ...] = (
    ("Bandai-Namco-Research-Motiondataset-1", "bandai_processed"),
    ("Bandai-Namco-Research-Motiondataset-2", "bandai2_processed"),
)
"""(dataset folder under ``<repo>/dataset/``, output folder under ``--out``)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="import_bandai.py", description=(__doc__ or "").strip(),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repo", type=Path, required=True,
                   help="clone of BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset")
    p.add_argument("--out", type=Path, default=Path("data"), help="parent of the output folders (default data/)")
    p.add_argument("--workers", type=int, default=1,
                   help="clips fitted in parallel, one process with one torch thread each (default 1)")
    p.add_argument("--body-model", default="standin", help="'standin' (default) or a SMPL/SMPL+H model path")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    p.add_argument("--min-frames", type=int, default=25, help="shorter clips are skipped (default 25)")
    p.add_argument("--pose-iters", type=int, default=None, help="pose-fit iterations (default 250)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads with --workers 1 (default: torch's)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    g.add_argument("--resume", action="store_true", help="keep the clips already written and fit the rest")
    return p


def dataset_folders(repo: Path) -> list[tuple[Path, str]]:
    """``(BVH folder, output name)`` of both datasets; :class:`InputError` naming the first folder
    that is missing or holds no ``.bvh`` file."""
    from smartmocap.data.bvh_import import find_bvh_files
    from smartmocap.errors import InputError

    if not (repo / "dataset").is_dir():
        raise InputError(repo, "not a clone of Bandai-Namco-Research-Motiondataset (no dataset/ folder)")
    out = []
    for name, out_name in DATASETS:
        folder = repo / "dataset" / name / "data"
        if not folder.is_dir():
            zipped = folder.parent / "data.zip"
            hint = f" (unzip {zipped.name} there)" if zipped.exists() else ""
            raise InputError(folder, f"folder missing{hint}")
        try:
            find_bvh_files(folder)
        except InputError as e:
            raise InputError(folder, f"{e.problem} (searched recursively)") from None
        out.append((folder, out_name))
    return out


def check_outputs(jobs: list[tuple[Path, str]], out: Path, overwrite: bool, resume: bool) -> None:
    """Without ``overwrite`` / ``resume``, :class:`InputError` when any output of either dataset
    exists (so that the second dataset's folder cannot stop the run after the first's import)."""
    from smartmocap.data.bvh_import import CONFIG_NAME, REPORT_NAME, find_bvh_files
    from smartmocap.errors import InputError

    if overwrite or resume:
        return
    for folder, out_name in jobs:
        d = out / out_name
        files, _ = find_bvh_files(folder)
        outputs = [d / REPORT_NAME, d / CONFIG_NAME, *(d / (f.stem + ".npz") for f in files)]
        existing = [p for p in outputs if p.exists()]
        if existing:
            raise InputError(d, f"{len(existing)} output file(s) exist (e.g. {existing[0].name}); pass --overwrite "
                                "to replace them, or --resume to keep the finished clips and fit the rest")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from smartmocap.cli.import_bvh_cmd import config_from_args, run_import, summary_line
    from smartmocap.errors import run_reporting_errors

    def import_all() -> int:
        config_from_args(args)  # option errors before any work
        jobs = dataset_folders(args.repo)
        check_outputs(jobs, args.out, args.overwrite, args.resume)
        for folder, out_name in jobs:
            print(f"{folder} -> {args.out / out_name}", file=sys.stderr)
            summary = run_import(folder, args.out / out_name, "bandai", args)
            print(summary_line(summary))
        return 0

    return run_reporting_errors(import_all, interrupted="interrupted (rerun with --resume to continue)")


if __name__ == "__main__":
    sys.exit(main())
