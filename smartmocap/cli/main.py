"""``smartmocap`` entry point.

Each sub-command lives in its own module under ``smartmocap.cli`` and exposes ``HELP`` (one
line), ``add_arguments(parser)`` and ``run(args) -> int``. Modules import heavy dependencies
inside ``add_arguments`` / ``run``, and only the command being run gets its arguments added
(``add_arguments`` may import the library to take choices and defaults from it), so that
``smartmocap --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from smartmocap import __version__
from smartmocap.errors import run_reporting_errors

# (command, module) in the order ``smartmocap --help`` lists them.
COMMANDS: list[tuple[str, str]] = [
    ("demo", "smartmocap.cli.demo_cmd"),
    ("detect", "smartmocap.cli.detect_cmd"),
    ("inspect", "smartmocap.cli.inspect_cmd"),
    ("body-model", "smartmocap.cli.body_model_cmd"),
    ("synth", "smartmocap.cli.synth_cmd"),
    ("import-bvh", "smartmocap.cli.import_bvh_cmd"),
    ("import-amass", "smartmocap.cli.import_amass_cmd"),
    ("train-prior", "smartmocap.cli.train_prior_cmd"),
    ("train-regressor", "smartmocap.cli.train_regressor_cmd"),
    ("regress", "smartmocap.cli.regress_cmd"),
    ("fit", "smartmocap.cli.fit_cmd"),
    ("evaluate", "smartmocap.cli.evaluate_cmd"),
    ("render", "smartmocap.cli.render_cmd"),
    ("view", "smartmocap.cli.view_cmd"),
    ("export", "smartmocap.cli.export_cmd"),
]


def _available() -> list[tuple[str, object]]:
    out = []
    for name, modname in COMMANDS:
        try:
            out.append((name, importlib.import_module(modname)))
        except ModuleNotFoundError as e:  # a command whose module is not installed
            if e.name != modname:
                raise
    return out


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the command named in it gets its arguments (all when None)."""
    wanted = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    parser = argparse.ArgumentParser(
        prog="smartmocap",
        description="Human and camera motion from 2D keypoints of uncalibrated cameras.",
    )
    parser.add_argument("--version", action="version", version=f"smartmocap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, mod in _available():
        p = sub.add_parser(name, help=mod.HELP, description=(mod.__doc__ or mod.HELP).strip(),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if wanted is None or name == wanted:
            mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    return run_reporting_errors(lambda: int(args._run(args) or 0))


if __name__ == "__main__":
    sys.exit(main())
