"""`polycepta train`'s options come from TrainConfig; the shipped recipe is a named preset."""

from __future__ import annotations

import dataclasses

import pytest

from polycepta.appearance.checkpoint import DEFAULT_MODEL, read_checkpoint
from polycepta.cli import build_parser
from polycepta.commands.train import train_settings
from polycepta.structures import PolyceptaError
from polycepta.train.config import MemoryFitConfig, TrainConfig
from polycepta.train.presets import PRESETS, preset


def _settings(*options: str):
    return train_settings(build_parser().parse_args(["train", "DATA", *options]))


def _train_help(capsys) -> str:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_no_options_train_with_the_config_defaults_and_no_memory():
    assert _settings() == (TrainConfig(), None)


def test_every_config_field_is_an_option_whose_help_shows_its_default(capsys):
    text = _train_help(capsys)
    for name in ("epochs", "max_gap", "lr", "tau_f", "select_by", "seed"):
        option = "--" + name.replace("_", "-")
        shown = f"(default: {getattr(TrainConfig(), name)})"
        assert option in text and shown in text[text.index(option + " ") :], name
    assert "--validation-gaps" in text and "(default: 1 30)" in text
    assert "--symmetric-loss {yes,no}" in text


def test_options_and_their_older_spellings_set_the_fields():
    config, _ = _settings("--epochs", "2", "--max-gap", "4", "--symmetric", "--no-orth")
    assert config == TrainConfig(epochs=2, max_gap=4, symmetric_loss=True, use_orthogonality=False)
    config, _ = _settings("--no-erasure", "--symmetric-loss", "no", "--validation-gaps", "1", "5")
    assert config == TrainConfig(state_erasure=False, validation_gaps=(1, 5))


def test_removed_options_are_refused():
    for option in ("--identity-weight", "--freeze-skip"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["train", "DATA", option, "1"])
    assert "identity_weight" not in {f.name for f in dataclasses.fields(TrainConfig)}
    assert "train_skip" not in {f.name for f in dataclasses.fields(TrainConfig)}


def test_the_shipped_preset_is_the_recipe_of_make_default_model():
    recipe = PRESETS["shipped"]
    assert recipe.train == TrainConfig(
        epochs=5, lr=1e-3, symmetric_loss=True, prediction_weight=3.0, max_gap=5
    )
    assert recipe.memory == MemoryFitConfig()
    assert recipe.changes() == {"max_gap": 5, "symmetric_loss": True, "prediction_weight": 3.0}


def test_the_shipped_model_was_trained_with_the_shipped_preset():
    meta = read_checkpoint(DEFAULT_MODEL)["metadata"]
    trained = dict(meta["train_config"])
    # Fields removed since (measured and not kept) were at their neutral values.
    assert trained.pop("identity_weight") == 0.0 and trained.pop("train_skip") is True
    recipe = PRESETS["shipped"]
    assert trained == json_like(dataclasses.asdict(recipe.train))
    # The fields that shape the fit (bucket_cells only lays the same loss out in memory).
    shaping = ("gaps", "tau", "steps", "lr")
    fitted = {k: meta["memory_fit"][k] for k in shaping}
    assert fitted == {k: json_like(dataclasses.asdict(recipe.memory))[k] for k in shaping}


def json_like(values: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def test_preset_on_the_command_line_options_given_still_win():
    shipped = PRESETS["shipped"]
    assert _settings("--preset", "shipped") == (shipped.train, shipped.memory)
    # An option equal to the plain default still wins over the preset, in either order.
    config, memory = _settings("--max-gap", "1", "--preset", "shipped", "--memory", "none")
    assert config == dataclasses.replace(shipped.train, max_gap=1) and memory is None
    assert _settings("--memory", "gated")[1] == MemoryFitConfig()


def test_unknown_presets_are_refused_with_the_known_names(capsys):
    with pytest.raises(PolyceptaError, match="shipped"):
        preset("fast")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "DATA", "--preset", "fast"])
    assert "shipped" in capsys.readouterr().err
