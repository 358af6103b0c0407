"""``mace.tune_many`` and the restarts of ``mace.tune`` on the serial executor (the Ray
executor has its own tests in ``tests/on_ray``, run by ``test_ray.py``), the thread-count API,
and saves that survive: every sample kind, atomic writes, checksums."""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor

import mace
from mace.campaign import CheckpointError
from mace.errors import FormatError, InputError, SimulationError
from mace.executors import RayExecutor, SerialExecutor, get_executor
from mace.inference import runtime
from mace.models import Gaussian, LatentPriorVAE, PointCloudVAE

KW: dict[str, Any] = dict(steps=12, samples=32, resample_every=3, quantile=0.25, lr=0.05)


class Target:
    def __init__(self, c: tuple[float, float]) -> None:
        self.c = torch.tensor(c)

    def score(self, x: Tensor) -> Tensor:
        return torch.exp(-((x - self.c) ** 2).sum(1))


class NaNTask:
    def score(self, x: Tensor) -> Tensor:
        return torch.full((len(x),), float("nan"))


class InterruptOnCall(Target):
    def score(self, x: Tensor) -> Tensor:
        raise KeyboardInterrupt


def targets(n: int) -> list[Target]:
    return [Target((0.4 * i - 1.0, 0.5 - 0.2 * i)) for i in range(n)]


def same(a: Any, b: Any) -> None:
    """Two results are the same run: tensors, history (but wall times), best, restarts."""
    for p, q in zip(a.model.tunable_parameters(), b.model.tunable_parameters(), strict=True):
        assert torch.equal(p, q)
    for name, col in a.history.to_dict().items():
        if name != "elapsed":
            np.testing.assert_array_equal(col, getattr(b.history, name))
    sa, ca = a.best(5)
    sb, cb = b.best(5)
    assert torch.equal(torch.as_tensor(np.asarray(sa)), torch.as_tensor(np.asarray(sb)))
    assert torch.equal(ca, cb)
    assert [(r["seed"], r["kept"]) for r in a.restarts] == [
        (r["seed"], r["kept"]) for r in b.restarts
    ]


# --------------------------------------------------------------------------------------------
# tune_many, serial
# --------------------------------------------------------------------------------------------


def test_each_task_is_tune_with_its_seed_in_task_order() -> None:
    tasks = targets(3)
    c = mace.tune_many(Gaussian(2), tasks, seeds=[5, 6, 7], progress=False, **KW)
    assert isinstance(c, mace.Campaign) and len(c) == 3 and c.completed == [0, 1, 2]
    assert not c.errors and not c.interrupted and c.executor == "serial" and c.resumed == []
    for task, seed, r in zip(tasks, [5, 6, 7], c, strict=True):
        same(r, mace.tune(Gaussian(2), task, seed=seed, progress=False, **KW))
    default = mace.tune_many(Gaussian(2), tasks, progress=False, **KW)  # seeds 0, 1, 2
    same(default[2], mace.tune(Gaussian(2), tasks[2], seed=2, progress=False, **KW))
    assert "3/3 done" in repr(c) and c.timings["tuning"] > 0


def test_schedule_and_restarts_go_through() -> None:
    sched = mace.Schedule(steps=9, samples=24, resample_every=3, quantile=0.25, lr=0.05)
    task = targets(1)[0]
    c = mace.tune_many(Gaussian(2), [task], seeds=[3], schedule=sched, restarts=3, progress=False)
    direct = mace.tune(Gaussian(2), task, seed=3, schedule=sched, restarts=3, progress=False)
    same(c[0], direct)
    assert len(c[0].restarts) == 3 and c[0].config["restarts"] == 3
    # restarts through an executor object: the same runs
    same(mace.tune(Gaussian(2), task, seed=3, schedule=sched, restarts=3, progress=False,
                   executor=SerialExecutor()), direct)  # fmt: skip


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(steps=0), "^steps:"),
        (dict(seed=1), "^seed:"),
        (dict(seeds=[1]), "^seeds: expected 2 seeds"),
        (dict(seeds=[1, -1.5]), "^seeds:"),
        (dict(seeds="ab"), "^seeds:"),
        (dict(executor="dask"), "^executor:"),
        (dict(restarts=0), "^restarts:"),
    ],
)
def test_bad_arguments_are_refused_before_anything_runs(kwargs: dict, match: str) -> None:
    args = dict(KW, progress=False) | kwargs
    with pytest.raises(InputError, match=match):
        mace.tune_many(Gaussian(2), targets(2), **args)


def test_tasks_are_checked() -> None:
    with pytest.raises(InputError, match="^tasks: expected at least one task"):
        mace.tune_many(Gaussian(2), [], **KW)
    with pytest.raises(InputError, match="^tasks: expected an object with the methods score"):
        mace.tune_many(Gaussian(2), [targets(1)[0], object()], **KW)


def test_a_failing_observation_fails_alone(caplog: pytest.LogCaptureFixture) -> None:
    tasks: list[Any] = targets(3)
    tasks[1] = NaNTask()
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        c = mace.tune_many(Gaussian(2), tasks, progress=False, **KW)
    assert c.completed == [0, 2] and c[1] is None
    assert list(c.errors) == [1] and isinstance(c.errors[1], SimulationError)
    assert "observation 1 failed: SimulationError" in caplog.text
    assert "1 failed" in repr(c)


def test_ctrl_c_returns_what_finished_marked_interrupted() -> None:
    tasks: list[Any] = targets(4)
    tasks[2] = InterruptOnCall((0.0, 0.0))
    c = mace.tune_many(Gaussian(2), tasks, progress=False, **KW)
    assert c.interrupted and c.completed == [0, 1] and c[2] is None and c[3] is None


def test_checkpoints_resume_with_the_same_results(tmp_path: Path) -> None:
    ckpt = tmp_path / "campaign"
    tasks = targets(3)
    first = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=ckpt, progress=False, **KW)
    assert sorted(p.name for p in ckpt.iterdir()) == [
        ".lock", "campaign.json", "obs-00000", "obs-00001", "obs-00002"
    ]  # fmt: skip
    assert sorted(p.name for p in (ckpt / "obs-00000").iterdir()) == [
        "checkpoint.json", "history.npz", "result.json", "state.pt"
    ]  # fmt: skip
    # a driver killed after the first observation: the others are gone
    for name in ("obs-00001", "obs-00002"):
        for f in (ckpt / name).iterdir():
            f.unlink()
        (ckpt / name).rmdir()
    again = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=ckpt, progress=False, **KW)
    assert again.resumed == [0] and again.completed == [0, 1, 2]
    for a, b in zip(first, again, strict=True):
        same(a, b)
    done = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=ckpt, progress=False, **KW)
    assert done.resumed == [0, 1, 2]


def test_a_damaged_checkpoint_is_tuned_again(tmp_path: Path, caplog: Any) -> None:
    ckpt = tmp_path / "campaign"
    tasks = targets(2)
    first = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=ckpt, progress=False, **KW)
    state = ckpt / "obs-00001" / "state.pt"
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF
    state.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=ckpt, progress=False, **KW)
    assert again.resumed == [0] and "observation 1: its checkpoint cannot be read" in caplog.text
    same(first[1], again[1])


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (dict(steps=13), "the tune arguments differ"),
        (dict(seeds=[9, 1, 2]), "the seeds differ"),
        (dict(tasks=3), "tasks [2] differ"),
        (dict(tasks=4), "3 tasks, now 4"),
        (dict(prior=Gaussian(2, mean=0.5)), "the prior differ"),
        (dict(restarts=2), "restarts 1, now 2"),
    ],
)
def test_a_checkpoint_of_other_arguments_is_refused(
    tmp_path: Path, change: dict, says: str
) -> None:
    ckpt = tmp_path / "campaign"
    mace.tune_many(Gaussian(2), targets(3), checkpoint_dir=ckpt, progress=False, **KW)
    change = dict(change)
    prior = change.pop("prior", Gaussian(2))
    tasks = targets(3)
    if "tasks" in change:
        count = change.pop("tasks")
        tasks = targets(count) if count != 3 else [*tasks[:2], Target((9.0, 9.0))]
    with pytest.raises(CheckpointError, match="holds a campaign with other arguments") as e:
        mace.tune_many(prior, tasks, checkpoint_dir=ckpt, progress=False, **(dict(KW) | change))
    assert says in str(e.value) and isinstance(e.value, InputError)


def test_a_folder_that_is_not_a_campaign_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(CheckpointError, match="non-empty directory without campaign.json"):
        mace.tune_many(Gaussian(2), targets(1), checkpoint_dir=tmp_path, progress=False, **KW)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_executors_are_named_and_ray_is_validated() -> None:
    assert isinstance(get_executor(None), SerialExecutor)
    assert isinstance(get_executor("serial"), SerialExecutor)
    assert isinstance(get_executor("ray"), RayExecutor)
    ex = RayExecutor(address="127.0.0.1:6379", cpus_per_task=2)
    assert get_executor(ex) is ex and "cpus_per_task=2" in repr(ex)
    with pytest.raises(InputError, match="^cpus_per_task:"):
        RayExecutor(cpus_per_task=0)
    with pytest.raises(InputError, match="^address:"):
        RayExecutor(address=6379)  # type: ignore[arg-type]


def test_the_serial_domain_evaluation_is_unchanged_by_the_executor_argument() -> None:
    d = mace.domains.get("completion", draws=16)
    kw = dict(n=1, steps=4, progress=False, verbose=False, methods=("prior", "mace"))
    a = d.evaluate(**kw)
    b = d.evaluate(executor="serial", **kw)
    assert a.per_observation.keys() == b.per_observation.keys()
    for g, table in a.per_observation.items():
        for m, cols in table.items():
            for k, x in cols.items():
                if k != "time s":
                    np.testing.assert_array_equal(x, b.per_observation[g][m][k])


# --------------------------------------------------------------------------------------------
# The Rust core's threads
# --------------------------------------------------------------------------------------------


def test_set_num_threads_sets_the_kernels_pool_and_returns_the_previous() -> None:
    before = mace.num_threads()
    try:
        assert mace.set_num_threads(1) == before
        assert mace.num_threads() == 1
        a = mace.scoring.chamfer_k(np.ones((4, 64, 3), np.float32), np.zeros((32, 3), np.float32))
        assert mace.set_num_threads(3) == 1 and mace.num_threads() == 3
        b = mace.scoring.chamfer_k(np.ones((4, 64, 3), np.float32), np.zeros((32, 3), np.float32))
        np.testing.assert_array_equal(a, b)
    finally:
        mace.set_num_threads(0)
    assert mace.num_threads() >= 1
    for bad in (-1, 1.5, True, 2**40, "2"):
        with pytest.raises(InputError, match="^n: expected an integer in"):
            mace.set_num_threads(bad)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# Saves: every sample kind, the subset outcome, atomic writes, checksums
# --------------------------------------------------------------------------------------------


def tiny_prior() -> LatentPriorVAE:
    torch.manual_seed(0)
    vae = PointCloudVAE(
        latent_dim=4, num_points=64, encoder_channels=(8, 16), encoder_hidden=16,
        decoder_channels=(16, 32), sigma_z=0.2,
    )  # fmt: skip
    return LatentPriorVAE(vae.requires_grad_(False).eval())


class CloudTask:
    def score(self, x: Any) -> Tensor:
        return torch.exp(-x.points.square().mean((1, 2)))


def test_latent_samples_survive_save_and_load(tmp_path: Path) -> None:
    result = mace.tune(tiny_prior(), CloudTask(), progress=False, **KW)
    loaded = mace.TuneResult.load(result.save(tmp_path / "run"), tiny_prior())
    (sa, ca), (sb, cb) = result.best(4), loaded.best(4)
    assert type(sb).__name__ == "LatentSamples"
    assert torch.equal(sa.points, sb.points) and torch.equal(sa.z, sb.z)
    assert torch.equal(ca, cb)


def test_subset_outcome_and_restarts_survive_save_and_load(tmp_path: Path) -> None:
    result = mace.tune(
        Gaussian(2), targets(1)[0], method="subset", level=0.5, restarts=2, progress=False, **KW
    )
    loaded = mace.TuneResult.load(result.save(tmp_path / "run"), Gaussian(2))
    assert loaded.levels == result.levels and loaded.reached == result.reached
    assert loaded.message == result.message and loaded.simulations == result.simulations
    assert loaded.probability == result.probability
    assert result.population is not None and loaded.population is not None
    assert torch.equal(loaded.population[0], result.population[0])
    assert torch.equal(loaded.population[1], result.population[1])
    assert loaded.restarts == json.loads(json.dumps(result.restarts))


def test_unsaveable_samples_say_so_after_load(tmp_path: Path) -> None:
    class Opaque:
        def __init__(self, x: Tensor) -> None:
            self.x = x

        def __len__(self) -> int:
            return len(self.x)

        def __getitem__(self, i: Any) -> Opaque:
            return Opaque(self.x[i])

    class OpaqueModel(Gaussian):
        def sample(self, n: int) -> Any:
            return Opaque(super().sample(n))

        def log_prob(self, x: Any) -> Tensor:
            return super().log_prob(x.x)

    class OpaqueTask:
        def score(self, x: Any) -> Tensor:
            return torch.exp(-x.x.square().sum(1))

    result = mace.tune(OpaqueModel(2), OpaqueTask(), progress=False, **KW)
    loaded = mace.TuneResult.load(result.save(tmp_path / "run"), OpaqueModel(2))
    with pytest.raises(RuntimeError, match="the best samples .*Opaque.* were not saved"):
        loaded.best()


def test_save_replaces_a_previous_save_but_never_other_files(tmp_path: Path) -> None:
    a = mace.tune(Gaussian(2), targets(1)[0], seed=1, progress=False, **KW)
    b = mace.tune(Gaussian(2), targets(1)[0], seed=2, progress=False, **KW)
    path = a.save(tmp_path / "run")
    b.save(path)
    same(mace.TuneResult.load(path, Gaussian(2)), b)
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary folders left
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="non-empty directory that holds no save"):
        a.save(tmp_path / "mine")
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="exists and is not a directory"):
        a.save(tmp_path / "file")


def test_load_detects_flipped_bytes_and_mixed_saves(tmp_path: Path) -> None:
    a = mace.tune(Gaussian(2), targets(1)[0], seed=1, progress=False, **KW)
    b = mace.tune(Gaussian(2), targets(1)[0], seed=2, progress=False, **KW)
    pa, pb = a.save(tmp_path / "a"), b.save(tmp_path / "b")
    (pa / "history.npz").write_bytes((pb / "history.npz").read_bytes())  # a mix
    model = Gaussian(2)
    before = [p.detach().clone() for p in model.tunable_parameters()]
    with pytest.raises(FormatError, match="history.npz: checksum mismatch") as e:
        mace.TuneResult.load(pa, model)
    assert e.value.path == str(pa / "history.npz")
    for p, q in zip(model.tunable_parameters(), before, strict=True):
        assert torch.equal(p, q)  # untouched
    state = pb / "state.pt"
    data = bytearray(state.read_bytes())
    data[100] ^= 0x01
    state.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="state.pt: checksum mismatch"):
        mace.TuneResult.load(pb, Gaussian(2))
    (pb / "state.pt").unlink()
    with pytest.raises(FormatError, match="state.pt: missing"):
        mace.TuneResult.load(pb, Gaussian(2))
    (pb / "result.json").write_text("{not json")
    with pytest.raises(FormatError, match="result.json: not valid JSON"):
        mace.TuneResult.load(pb, Gaussian(2))


# --------------------------------------------------------------------------------------------
# A tuning that diverges, and Ctrl-C at any moment
# --------------------------------------------------------------------------------------------


class NaNLogProb(Gaussian):
    """A model whose log-likelihood of the elites turns NaN (the draws' diagnostics are fine)."""

    def log_prob(self, x: Tensor) -> Tensor:
        lp = super().log_prob(x)
        return lp * float("nan") if torch.is_grad_enabled() else lp


@pytest.mark.parametrize("method", ["mace", "is", "subset"])
def test_a_huge_learning_rate_stops_with_an_error_naming_it(method: str) -> None:
    kw = dict(KW, lr=1e10, steps=40, progress=False, method=method, level=0.5)
    with pytest.raises(mace.TuningError, match=r"lr=1e\+10: a smaller lr may help"):
        mace.tune(Gaussian(2), targets(1)[0], **kw)


def test_a_nan_log_prob_is_blamed_on_log_prob_not_on_the_scores() -> None:
    with pytest.raises(mace.TuningError, match="^log_prob: returned non-finite values .* step 0"):
        mace.tune(NaNLogProb(2), targets(1)[0], progress=False, **KW)


class Slow(Target):
    def score(self, x: Tensor) -> Tensor:
        time.sleep(0.01)
        return super().score(x)


SLOW_RUN = dict(KW, steps=1800, progress=False)  # at least 6 s unless interrupted


def test_a_sigint_that_a_library_swallows_still_interrupts(monkeypatch: pytest.MonkeyPatch) -> None:
    def swallowing_warm_up() -> float:  # like torch's lazy triton import: catches everything
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        except BaseException:  # noqa: BLE001
            pass
        return 0.0

    monkeypatch.setattr(runtime, "warm_up", swallowing_warm_up)
    result = mace.tune(Gaussian(2), Slow((1.0, 0.0)), **SLOW_RUN)
    assert result.interrupted and len(result.history) == 0
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_sigint_during_the_set_up_gives_an_interrupted_result() -> None:
    class CopyInterrupted(Gaussian):  # Ctrl-C during tune's first copy of the model
        copies = 0

        def __deepcopy__(self, memo: dict) -> Any:
            CopyInterrupted.copies += 1
            if CopyInterrupted.copies == 1:
                raise KeyboardInterrupt
            return CopyInterrupted(2)

    prior = CopyInterrupted(2)
    result = mace.tune(prior, Slow((1.0, 0.0)), **SLOW_RUN)
    assert result.interrupted and len(result.history) == 0 and result.model is not None


def _sigint_once_tune_runs(delay: float) -> threading.Thread:
    """A thread that sends SIGINT ``delay`` s after ``mace.tune`` put in its handler (so that
    on a loaded machine the signal cannot land before the call, in the test itself)."""
    before = signal.getsignal(signal.SIGINT)

    def fire() -> None:
        t0 = time.monotonic()
        while signal.getsignal(signal.SIGINT) is before and time.monotonic() - t0 < 60:
            time.sleep(0.001)
        time.sleep(delay)
        os.kill(os.getpid(), signal.SIGINT)

    return threading.Thread(target=fire, daemon=True)


@pytest.mark.parametrize("delay", [0.01, 0.05, 0.2, 0.5])
def test_a_sigint_at_any_moment_gives_an_interrupted_result(delay: float) -> None:
    timer = _sigint_once_tune_runs(delay)
    timer.start()
    try:
        result = mace.tune(Gaussian(2), Slow((1.0, 0.0)), **SLOW_RUN)
    finally:
        timer.join()
    assert result.interrupted and len(result.history) < 1800
