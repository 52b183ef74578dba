"""The config system (smartmocap/config.py): docs, nested YAML, type checks, overrides, dumps."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import yaml

from smartmocap import config
from smartmocap.cli.main import main
from smartmocap.config import _nest
from smartmocap.errors import InputError
from smartmocap.fitting.config import FitConfig
from smartmocap.priors.train_config import TrainConfig, load_config
from smartmocap.synth.scene import SynthConfig

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "prior"


@dataclass
class Optim:
    lr: float = 1e-3
    """Peak learning rate."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas."""
    schedule: Literal["constant", "cosine"] = "constant"
    """Learning-rate schedule."""


@dataclass
class Model:
    width: int = 64
    """Channel width."""
    optim: Optim = field(default_factory=Optim)
    """Optimizer settings."""


@dataclass
class Run:
    out: str
    """Output folder (required)."""
    model: Model = field(default_factory=Model)
    """The model."""
    data: list[str] = field(default_factory=list)
    """Data folders."""
    weights: list[float] = field(default_factory=lambda: [1.0])
    """Loss weights."""
    speed: tuple[float, float] | None = None
    """Optional range."""
    root: Path = Path("runs")
    """A path."""
    verbose: bool = False
    """Chatty."""
    epochs: int = 3
    """Number of epochs."""


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "run.yaml"
    p.write_text(text)
    return p


def test_field_docs_and_listing():
    docs = config.field_docs(Run)
    assert docs["out"] == "Output folder (required)." and docs["model"] == "The model."
    keys = [f.key for f in config.describe(Run)]
    assert keys[:4] == ["out", "model.width", "model.optim.lr", "model.optim.betas"]
    listing = config.format_fields(Run)
    assert "out (str; required)" in listing
    assert "model.optim.schedule ('constant' | 'cosine'; default constant)" in listing
    assert "speed (tuple[float, float] | None; default null)" in listing and "Adam betas." in listing
    # every field of the ported configs is documented
    for cls in (TrainConfig, SynthConfig):
        assert all(config.field_docs(cls).values()), cls


def test_nested_yaml_loads_with_types_converted(tmp_path):
    p = _write(tmp_path, "out: o\nmodel:\n  width: 8\n  optim:\n    lr: 1e-4\n    betas: [0.5, 0.9]\n"
                         "weights: [1, 2.5]\nspeed: [1, 2]\nroot: /x\ndata: one\n_meta: {anything: 1}\n")
    run = config.load(Run, p)
    assert run == Run(out="o", model=Model(width=8, optim=Optim(lr=1e-4, betas=(0.5, 0.9))), weights=[1.0, 2.5],
                      speed=(1.0, 2.0), root=Path("/x"), data=["one"])
    assert isinstance(run.model.optim.lr, float) and isinstance(run.weights[0], float)
    assert config.load(Run, _write(tmp_path, "out: o\nmodel: {optim: {schedule: cosine}}\n")).model.width == 64


def test_unknown_key_names_the_file_and_the_dotted_key(tmp_path):
    p = _write(tmp_path, "out: o\nmodel:\n  optim:\n    lrr: 1.0\n")
    with pytest.raises(InputError) as e:
        config.load(Run, p)
    assert e.value.path == p
    assert "unknown config key 'model.optim.lrr' (did you mean 'model.optim.lr'?)" in e.value.problem
    assert "known keys of 'model.optim' (Optim): lr, betas, schedule" in e.value.problem
    with pytest.raises(InputError, match=r"unknown config key 'epoch'.*known keys: out, model, data"):
        config.load(Run, _write(tmp_path, "out: o\nepoch: 3\n"))


@pytest.mark.parametrize("text, message", [
    ("model: {width: wide}", "config key 'model.width' must be an integer, got 'wide' (str)"),
    ("model: {width: 2.0}", "config key 'model.width' must be an integer"),
    ("verbose: 'yes'", "config key 'verbose' must be true or false"),
    ("epochs: true", "config key 'epochs' must be an integer, got True (bool)"),
    ("model: {optim: {schedule: linear}}", "config key 'model.optim.schedule' must be one of 'constant', 'cosine'"),
    ("model: {optim: {betas: [0.9]}}", "config key 'model.optim.betas' must be a list of 2"),
    ("weights: [1, x]", "config key 'weights[1]' must be a number, got 'x'"),
    ("data: [a, 3]", "config key 'data[1]' must be a string"),
    ("speed: 2", "config key 'speed' must be a tuple[float, float] | None"),
    ("model: 3", "config key 'model' must be a mapping of Model keys"),
    ("out: 3", "config key 'out' must be a string"),
])
def test_wrong_types_are_refused(tmp_path, text, message):
    p = _write(tmp_path, "out: o\n" + text + "\n") if not text.startswith("out") else _write(tmp_path, text + "\n")
    with pytest.raises(InputError) as e:
        config.load(Run, p)
    assert e.value.path == p and message in e.value.problem, e.value.problem


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="config file not found"):
        config.load(Run, tmp_path / "nope.yaml")
    with pytest.raises(InputError, match="invalid YAML"):
        config.load(Run, _write(tmp_path, "out: [\n"))
    with pytest.raises(InputError, match="must be a mapping of keys, got list"):
        config.load(Run, _write(tmp_path, "- a\n"))
    with pytest.raises(InputError, match="missing required config key 'out'"):
        config.load(Run, _write(tmp_path, "epochs: 1\n"))


def test_set_overrides_nested_and_flat_keys_last(tmp_path):
    p = _write(tmp_path, "out: o\nepochs: 5\nmodel: {width: 8, optim: {lr: 0.1}}\n")
    run = config.load(Run, p, overrides={"epochs": 6, "model.width": 9, "out": None},
                      sets=["model.optim.lr=1e-2", "epochs=7", "data=[a, b]", "speed=null", "verbose=true"])
    assert (run.out, run.epochs, run.model.width, run.model.optim.lr) == ("o", 7, 9, 0.01)
    assert run.data == ["a", "b"] and run.speed is None and run.verbose is True
    assert run.model.optim.betas == (0.9, 0.999)  # untouched siblings keep their values


@pytest.mark.parametrize("item, message", [
    ("model.widht=3", "override 'model.widht=3': unknown config key 'model.widht' (did you mean 'model.width'?)"),
    ("nope=1", "override 'nope=1': unknown config key 'nope'; known keys: out, model"),
    ("epochs.x=1", "unknown config key 'epochs.x': 'epochs' has no sub-keys"),
    ("epochs=many", "override 'epochs=many': config key 'epochs' must be an integer"),
    ("epochs", "must be KEY=VALUE"),
    ("=3", "must be KEY=VALUE"),
])
def test_set_errors_name_the_key(item, message):
    with pytest.raises(InputError) as e:
        config.load(Run, overrides={"out": "o"}, sets=[item])
    assert e.value.path is None and message in e.value.problem, e.value.problem


def test_resolved_config_round_trips(tmp_path):
    run = Run(out="o", model=Model(width=5, optim=Optim(betas=(0.1, 0.2), schedule="cosine")), data=["x"],
              speed=(0.5, 2.0), root=Path("/r"), verbose=True)
    d = config.to_dict(run)
    assert d["model"]["optim"]["betas"] == [0.1, 0.2] and d["root"] == "/r"  # plain YAML types
    path = config.dump(run, tmp_path / "resolved.yaml", extra={"_run": {"torch": "x"}})
    assert yaml.safe_load(path.read_text())["_run"] == {"torch": "x"}
    assert config.load(Run, path) == run
    assert config.from_dict(Run, d) == run
    tc = dataclasses.replace(TrainConfig(), data=["a", "b"], speed_range=[0.7, 1.4], prior="pose")
    assert config.load(TrainConfig, config.dump(tc, tmp_path / "t.yaml")) == tc


def test_command_line_helpers(tmp_path, capsys):
    p = argparse.ArgumentParser(prog="demo")
    config.add_arguments(p, Run)
    config.add_field_argument(p, Run, "out", "--out")
    config.add_field_argument(p, Run, "model.width", "--width")
    config.add_field_argument(p, Run, "data", "--data")
    config.add_field_argument(p, Run, "verbose", "--verbose", const=True)
    help_text = p.format_help()
    assert "Channel width (default: 64) [config key model.width]" in " ".join(help_text.split())
    f = _write(tmp_path, "out: from_file\nmodel: {width: 3}\nepochs: 9\n")
    args = p.parse_args(["--config", str(f), "--width", "4", "--data", "a", "b", "--set", "model.width=5"])
    run = config.resolve(args)
    assert (run.out, run.model.width, run.data, run.epochs, run.verbose) == ("from_file", 5, ["a", "b"], 9, False)
    run = config.resolve(p.parse_args(["--out", "x", "--verbose"]), implied={"out": "implied", "epochs": 1})
    assert (run.out, run.epochs, run.verbose) == ("x", 1, True)  # flags beat what the command implies
    with pytest.raises(InputError, match=r"missing required config key 'out': give it with --out, --set out=VALUE"):
        config.resolve(p.parse_args([]))
    with pytest.raises(SystemExit):
        p.parse_args(["--help-config"])
    assert "model.optim.lr (float; default 0.001)" in capsys.readouterr().out


def test_train_prior_yaml_files_and_flags(tmp_path, capsys):
    for name in ("cpu.yaml", "paper.yaml", "pose.yaml"):
        cfg = load_config(CONFIGS / name)
        assert config.load(TrainConfig, config.dump(cfg, tmp_path / name)) == cfg
    cfg = load_config(CONFIGS / "cpu.yaml", overrides={"data": ["d"]}, sets=["kl_max=0.01", "speed_range=[0.8, 1.2]"])
    assert (cfg.kl_max, cfg.speed_range, cfg.data, cfg.width) == (0.01, [0.8, 1.2], ["d"], 256)
    rc = main(["train-prior", "--config", str(CONFIGS / "cpu.yaml"), "--data", str(tmp_path), "--set", "widht=8"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown config key 'widht' (did you mean 'width'?)" in err and len(err.splitlines()) == 1
    rc = main(["train-prior", "--config", str(CONFIGS / "cpu.yaml"), "--set", "lr_schedule=linear"])
    assert rc == 2 and "'lr_schedule' must be one of 'constant', 'cosine'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train-prior", "--help-config"])
    listing = capsys.readouterr().out
    assert "log_every (int; default 50)" in listing and "val_pool (list[str]; default ['*'])" in listing


def test_dotted_keys_three_levels_deep_with_a_shared_prefix_all_apply():
    """Two overrides under one nested config (``init.mvg.*``) both reach it."""
    assert _nest({"a.b.c": 1, "a.b.d": 2}) == {"a": {"b": {"c": 1, "d": 2}}}
    assert _nest({"a": {"b": {"e": 4}}, "a.b.c": 1}) == {"a": {"b": {"e": 4, "c": 1}}}
    cfg = config.load(FitConfig, None, overrides={"sequence": "s", "out": "o", "init.mvg.init_pairs": 1,
                                                  "init.mvg.scale": "baseline"})
    assert cfg.init.mvg.init_pairs == 1 and cfg.init.mvg.scale == "baseline"
