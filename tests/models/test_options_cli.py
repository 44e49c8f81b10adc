"""Command-line flags generated from option declarations (``models.options_cli``)."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from models.options import option_fields
from models.options_cli import config_command, parsed


def _flags(help_text: str) -> set[str]:
    return {word.strip("│ ,") for word in help_text.split() if word.startswith("--")}


@pytest.mark.parametrize("module", ["models.train.occupancy", "models.train.completion"])
def test_every_training_config_field_is_a_flag(module):
    import importlib

    import typer

    config = importlib.import_module(module).TrainConfig
    app = typer.Typer()
    app.command()(config_command(config, print, "train"))
    result = CliRunner().invoke(app, ["--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert {f"--{o.name.replace('_', '-')}" for o in option_fields(config)} <= _flags(result.output)


def test_grid_prior_train_offers_every_config_field_and_its_own_three(capsys):
    from models.train import grid_prior

    with pytest.raises(SystemExit) as exit_:
        grid_prior.main(["train", "--help"])
    assert exit_.value.code == 0
    expected = {f"--{o.name.replace('_', '-')}" for o in option_fields(grid_prior.TrainConfig)}
    assert expected | {"--folder", "--run", "--threads"} <= _flags(capsys.readouterr().out)


def test_a_config_command_builds_the_config_from_its_flags(tmp_path):
    import typer

    from models.train.grid_prior import TrainConfig

    seen = []
    app = typer.Typer()
    app.command()(config_command(TrainConfig, seen.append, "train"))
    result = CliRunner().invoke(
        app, ["--steps", "12", "--lr-decay-at", "5,9", "--init", str(tmp_path / "w.pt")]
    )
    assert result.exit_code == 0, result.output
    assert seen == [TrainConfig(steps=12, lr_decay_at=(5, 9), init=tmp_path / "w.pt")]


def test_grid_prior_train_command_passes_its_options_to_the_trainer(monkeypatch, tmp_path):
    from models.train import grid_prior

    calls = []
    monkeypatch.setattr(grid_prior, "train", lambda folder, run, config: calls.append((folder, run, config)))
    with pytest.raises(SystemExit) as exit_:
        grid_prior.main(["train", "--folder", str(tmp_path), "--run", str(tmp_path / "r"), "--steps", "3",
                         "--lr-decay-at", "1,2"])  # fmt: skip
    assert exit_.value.code == 0
    assert calls == [(tmp_path, tmp_path / "r", grid_prior.TrainConfig(steps=3, lr_decay_at=(1, 2)))]


def test_a_boolean_that_defaults_to_true_can_be_switched_off():
    import typer

    from models.train.occupancy import TrainConfig

    seen = []
    app = typer.Typer()
    app.command()(config_command(TrainConfig, seen.append, "train"))
    assert CliRunner().invoke(app, ["--no-bf16", "--train-seeds", "3,9"]).exit_code == 0
    assert seen[0].bf16 is False and seen[0].train_seeds == (3, 9)
    assert json.loads(json.dumps(str(seen[0].run))) == str(Path("runs/occ-light"))


def test_tuple_flags_parse_to_numbers_and_scene_vectors_stay_strings():
    from models.scene.options import SceneOptions
    from models.train.grid_prior import TrainConfig

    decay = next(o for o in option_fields(TrainConfig) if o.name == "lr_decay_at")
    crop = next(o for o in option_fields(SceneOptions) if o.name == "crop")
    assert parsed(decay, "5500, 7200") == (5500, 7200)
    assert parsed(crop, "0,0,0,1,1,1") == "0,0,0,1,1,1"
