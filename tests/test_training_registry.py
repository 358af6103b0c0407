"""The training package (issue #22): one trainer per model family in mace.training.registry,
the ``mace train`` commands built from it, and the old module paths kept."""

from __future__ import annotations

import dataclasses

import pytest

import mace
from mace import cli
from mace.training import registry

COMMANDS = ("boxes", "airplanes", "airplanes-cvae", "panda-ik", "panda-pose", "ik", "shapes")


def test_every_command_is_a_trainer_of_a_family():
    trainers = cli._trainers()
    assert tuple(trainers) == COMMANDS
    families = {name: t.family.name for name, t in trainers.items()}
    assert families == {
        "boxes": "vae",
        "airplanes": "vae",
        "airplanes-cvae": "vae",
        "panda-ik": "ik",
        "panda-pose": "ik",
        "ik": "ik",
        "shapes": "shapes",
    }
    for f in registry.FAMILIES.values():
        assert dataclasses.is_dataclass(f.config) and callable(f.train) and callable(f.summary)
        assert f.description and "\n" not in f.description
        assert registry.family(f.name) is f
    for t in trainers.values():
        assert isinstance(t.config, t.family.config)
        assert t.summary is t.family.summary


def test_train_help_lists_every_command_and_family(capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "--help"])
    out = capsys.readouterr().out
    for name, t in cli._trainers().items():
        assert name in out and t.help[:40] in " ".join(out.split())
    for f in registry.FAMILIES.values():
        assert f"  {f.name:8}{f.description}" in out


def test_commands_refuse_a_name_twice_or_a_stranger():
    shapes = registry.TRAINERS
    with pytest.raises(mace.InputError, match="no other trainer"):
        registry.commands(shapes, shapes)
    with pytest.raises(mace.InputError, match="a Trainer of that name"):
        registry.commands({"other": shapes["shapes"]})
    odd = dataclasses.replace(shapes["shapes"], name="odd", config=object())
    with pytest.raises(mace.InputError, match="family"):
        registry.commands({"odd": odd})
    with pytest.raises(mace.InputError, match="family"):
        registry.family("gan")


def test_old_module_paths_are_the_new_modules():
    import mace._trainloop
    import mace.ik_training
    import mace.shape_training
    import mace.training.ik
    import mace.training.loop
    import mace.training.shapes
    from mace.domains import _common

    assert mace._trainloop is mace.training.loop
    assert mace.ik_training is mace.training.ik
    assert mace.shape_training is mace.training.shapes
    assert _common.Trainer is registry.Trainer
    assert _common.vae_summary is registry.family("vae").summary
    assert _common.ik_summary is registry.family("ik").summary
    from mace.training import IKTrainConfig, RunState, ShapesConfig, train_ik

    assert IKTrainConfig is mace.training.ik.IKTrainConfig
    assert RunState is mace.training.loop.RunState
    assert ShapesConfig is mace.training.shapes.ShapesConfig
    assert train_ik is mace.training.ik.train_ik


def test_setting_a_vae_name_on_the_package_reaches_the_trainer(monkeypatch):
    import mace.training
    import mace.training.vae

    assert mace.training._RESUME_FIELDS is mace.training.vae._RESUME_FIELDS

    def rotate(x, angle):
        return x

    monkeypatch.setattr(mace.training, "rotate_z", rotate)
    assert mace.training.vae.rotate_z is rotate
    monkeypatch.undo()
    assert mace.training.vae.rotate_z is mace.training.rotate_z is not rotate
