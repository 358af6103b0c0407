"""The one training loop (mace._trainloop) and the trainers on it: stop, checkpoint, resume."""

from __future__ import annotations

import json
import os
import re
import signal

import pytest
import torch

import mace
from mace._trainloop import RunState, finish, run_loop
from mace.ik_training import IKTrainConfig, train_ik
from mace.training import TrainConfig, train_vae

TINY = dict(encoder_channels=(16, 32), encoder_hidden=32, decoder_channels=(32, 64))


def _untimed(history: list[dict[str, float]]) -> list[dict[str, float]]:
    return [{k: v for k, v in h.items() if k != "time"} for h in history]


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sb = b.state_dict()
    return all(torch.equal(v, sb[k]) for k, v in a.state_dict().items())


# ----------------------------------------------------------------------------- run_loop


def _toy_run(path, seed: int = 0) -> RunState:
    torch.manual_seed(seed)
    model = torch.nn.Linear(3, 1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(seed)
    return RunState(path, model, opt, gen, {"seed": seed})


def _toy_step(run: RunState, stop_at: int | None = None, how: str = "raise"):
    def step(it: int) -> dict[str, float]:
        x = torch.randn(8, 3, generator=run.generator)
        if it == stop_at:  # after this step's draws, before any update
            if how == "raise":
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGTERM)  # stops after this step
        loss = run.model(x).square().mean()
        run.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        run.optimizer.step()
        return {"loss": loss.item()}

    return step


def _loop(run: RunState, step, iterations: int = 6, **kw) -> list[str]:
    lines: list[str] = []
    run_loop(
        run,
        step,
        iterations=iterations,
        desc="toy",
        progress=False,
        checkpoint_every_s=1e9,
        say=lines.append,
        **kw,
    )
    return lines


@pytest.mark.parametrize("how", ["raise", "sigterm"])
def test_run_loop_stops_with_a_checkpoint_and_resumes_on_the_same_stream(tmp_path, how) -> None:
    straight = _toy_run(None)
    _loop(straight, _toy_step(straight))
    assert [h["iteration"] for h in straight.history] == [1, 2, 3, 4, 5, 6]

    before = signal.getsignal(signal.SIGTERM)
    ckpt = tmp_path / "checkpoint.pt"
    first = _toy_run(ckpt)
    lines: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        run_loop(
            first,
            _toy_step(first, stop_at=3, how=how),
            iterations=6,
            desc="toy",
            progress=False,
            checkpoint_every_s=1e9,
            say=lines.append,
        )
    assert signal.getsignal(signal.SIGTERM) is before
    done = 3 if how == "raise" else 4  # SIGTERM lets the step finish
    assert lines == [f"interrupted at iteration {done}; writing a checkpoint"]
    assert torch.load(ckpt, weights_only=True)["iteration"] == done

    resumed = _toy_run(ckpt)
    resumed.resume(["seed"], {}, lines.append)
    assert resumed.start == done
    _loop(resumed, _toy_step(resumed))
    assert _untimed(resumed.history) == _untimed(straight.history)
    assert _same_weights(resumed.model, straight.model)
    assert torch.load(ckpt, weights_only=True)["iteration"] == 6


def test_run_loop_logs_postfix_and_non_finite_loss(tmp_path) -> None:
    run = _toy_run(None)
    seen: list[int] = []

    def log_line(tail: list[dict[str, float]]) -> str:
        seen.append(len(tail))
        tail[-1]["extra"] = 1.0  # e.g. a held-out estimate, kept in the history
        return f"loss {tail[-1]['loss']:.1f}"

    lines = _loop(run, _toy_step(run), log_every=2, log_line=log_line, postfix=lambda r: {})
    assert seen == [2, 2, 2] and len(lines) == 3
    assert re.fullmatch(r"it 2/6  loss \d+\.\d  \d+\.\d{3} s/it  \d+\.\d min", lines[0])
    assert [h.get("extra") for h in run.history] == [None, 1.0] * 3
    assert list(run.history[0]) == ["iteration", "loss", "time"]

    bad = _toy_run(tmp_path / "c.pt")
    with pytest.raises(FloatingPointError, match="non-finite loss at iteration 1"):
        _loop(bad, lambda it: {"loss": float("nan")})
    assert not (tmp_path / "c.pt").exists()


def test_finish_writes_history_summary_and_export(tmp_path) -> None:
    lines: list[str] = []
    history = [{"iteration": 1, "loss": 0.5, "time": 0.1}]

    def export(folder):
        (folder / "w.pt").write_bytes(b"x" * 2000)
        return folder / "w.pt"

    finish(tmp_path, history, {"iterations": 1}, export, lines.append, what="float16 weights")
    assert json.loads((tmp_path / "history.json").read_text()) == history
    assert (tmp_path / "summary.json").read_text() == json.dumps({"iterations": 1}, indent=2)
    assert lines == [f"exported float16 weights to {tmp_path / 'w.pt'} (0.00 MB)"]
    finish(None, history, {}, export, lines.append)  # nowhere: nothing
    assert len(lines) == 1


# ---------------------------------------------------------------------------- trainers


def _vae_config(**kw) -> TrainConfig:
    base = dict(
        n_train=32,
        n_heldout=4,
        points=128,
        encoder_points=64,
        latent_dim=8,
        batch_size=16,
        lr=1e-3,
        iterations=8,
        log_every=3,
        model=TINY,
        threads=None,
        kl_warmup=2,
    )
    base.update(kw)
    return TrainConfig(**base)  # type: ignore[arg-type]


def _ik_config(**kw) -> IKTrainConfig:
    base = dict(
        n_train=3000,
        n_heldout=300,
        batch_size=64,
        iterations=8,
        warmup=2,
        hidden=16,
        layers=1,
        log_every=3,
        threads=None,
    )
    base.update(kw)
    return IKTrainConfig(**base)  # type: ignore[arg-type]


def _sigterm_at(prefix: str):
    def log(line: str) -> None:
        if line.startswith(prefix):
            os.kill(os.getpid(), signal.SIGTERM)

    return log


@pytest.mark.parametrize("how", ["sigterm", "step"])
def test_train_vae_stops_and_resumes_like_an_uninterrupted_run(tmp_path, monkeypatch, how):
    import mace.training

    straight = train_vae(_vae_config(), tmp_path / "a", progress=False)
    out = tmp_path / "b"
    if how == "sigterm":  # after the log line of step 3: stops before step 4
        with pytest.raises(KeyboardInterrupt):
            train_vae(_vae_config(), out, progress=False, log=_sigterm_at("it 3/"))
        done = 3
    else:  # Ctrl-C inside step 5, after its random draws
        rotate, calls = mace.training.rotate_z, []

        def interrupted(*args):
            calls.append(1)
            if len(calls) == 5:
                raise KeyboardInterrupt
            return rotate(*args)

        monkeypatch.setattr(mace.training, "rotate_z", interrupted)
        with pytest.raises(KeyboardInterrupt):
            train_vae(_vae_config(), out, progress=False, log=lambda line: None)
        monkeypatch.setattr(mace.training, "rotate_z", rotate)
        done = 4
    assert torch.load(out / "checkpoint.pt", weights_only=True)["iteration"] == done
    assert not (out / "history.json").exists()

    resumed = train_vae(_vae_config(), out, resume=True, progress=False)
    assert _untimed(resumed.history) == _untimed(straight.history)
    assert _same_weights(resumed.model, straight.model)
    assert resumed.heldout_chamfer == straight.heldout_chamfer
    for run in ("a", "b"):
        saved = json.loads((tmp_path / run / "history.json").read_text())
        assert _untimed(saved) == _untimed(straight.history)


@pytest.mark.parametrize("how", ["sigterm", "step"])
def test_train_ik_stops_and_resumes_like_an_uninterrupted_run(tmp_path, monkeypatch, how):
    from mace.models import AutoregressiveIK

    straight = train_ik(_ik_config(), tmp_path / "a", progress=False, log=lambda line: None)
    out = tmp_path / "b"
    if how == "sigterm":  # after the log line (and held-out estimate) of step 6
        with pytest.raises(KeyboardInterrupt):
            train_ik(_ik_config(), out, progress=False, log=_sigterm_at("it 6/"))
        done = 6
    else:  # Ctrl-C inside step 3, after its minibatch draw
        log_prob, calls = AutoregressiveIK.log_prob, []

        def interrupted(self, *args, **kw):
            if torch.is_grad_enabled():  # a training step, not a held-out estimate
                calls.append(1)
                if len(calls) == 3:
                    raise KeyboardInterrupt
            return log_prob(self, *args, **kw)

        monkeypatch.setattr(AutoregressiveIK, "log_prob", interrupted)
        with pytest.raises(KeyboardInterrupt):
            train_ik(_ik_config(), out, progress=False, log=lambda line: None)
        monkeypatch.setattr(AutoregressiveIK, "log_prob", log_prob)
        done = 2
    assert torch.load(out / "checkpoint.pt", weights_only=True)["iteration"] == done

    resumed = train_ik(_ik_config(), out, resume=True, progress=False, log=lambda line: None)
    assert _untimed(resumed.history) == _untimed(straight.history)
    assert "heldout_ll" in resumed.history[5]
    assert _same_weights(resumed.model, straight.model)
    assert resumed.heldout_log_likelihood == straight.heldout_log_likelihood
    exported = AutoregressiveIK.load(out / "panda-ik.pt")
    assert exported.metadata["iterations_done"] == 8
    assert exported.metadata["format"] == "mace-autoregressive-ik/2"


# -------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(dataset="chairs"), "dataset: expected one of 'boxes', 'airplanes', got 'chairs'"),
        (dict(batch_size=0), "batch_size: expected an integer ≥ 1, got 0"),
        (dict(iterations=-1), "iterations: expected an integer ≥ 0, got -1"),
        (dict(encoder_points=0), "encoder_points: expected an integer ≥ 1 or None, got 0"),
        (dict(lr=0.0), "lr: expected a finite number > 0, got 0.0"),
        (dict(radius=float("nan")), "radius: expected a finite number > 0, got nan"),
        (dict(beta_kl=-1.0), "beta_kl: expected a finite number ≥ 0, got -1.0"),
    ],
)
def test_train_config_checks(change, message) -> None:
    with pytest.raises(mace.InputError, match=f"^{re.escape(message)}$"):
        train_vae(TrainConfig(**change), None, progress=False)


def test_train_vae_checks_data() -> None:
    message = "data: expected shape (n>0, N, 3), got shape (4, 3)"
    with pytest.raises(mace.InputError, match=f"^{re.escape(message)}$"):
        train_vae(_vae_config(), None, progress=False, data=torch.zeros(4, 3), heldout=None)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(batch_size=0), "batch_size: expected an integer ≥ 1, got 0"),
        (dict(layers=-1), "layers: expected an integer ≥ 0, got -1"),
        (dict(lr=float("inf")), "lr: expected a finite number > 0, got inf"),
        (dict(final_lr_fraction=0), "final_lr_fraction: expected a number in (0, 1], got 0"),
        (dict(final_lr_fraction=1.5), "final_lr_fraction: expected a number in (0, 1], got 1.5"),
    ],
)
def test_ik_train_config_checks(change, message) -> None:
    with pytest.raises(mace.InputError, match=f"^{re.escape(message)}$"):
        train_ik(IKTrainConfig(**change), None, progress=False)
