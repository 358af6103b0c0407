"""Campaign checkpoints (``mace.tune_many(checkpoint_dir=...)``) against what happens to
folders in real life (issue 19): every domain's tasks resumed, in this process and in
another; a checkpoint tied to its prior; two drivers on one folder; a full disk; a driver
killed at any moment; folders swapped, emptied, replaced by files or links."""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor

import mace
from mace import _digest
from mace.campaign import CheckpointError
from mace.inference import saves as _saves
from mace.models import Gaussian

HERE = Path(__file__).resolve().parent
KW: dict[str, Any] = dict(steps=6, samples=16, resample_every=2, quantile=0.25, lr=0.05)
DOMAINS = ("completion", "grasp", "reach")


class Target:
    def __init__(self, c: tuple[float, float]) -> None:
        self.c = torch.tensor(c)

    def score(self, x: Tensor) -> Tensor:
        return torch.exp(-((x - self.c) ** 2).sum(1))


def targets(n: int) -> list[Target]:
    return [Target((0.4 * i - 1.0, 0.5 - 0.2 * i)) for i in range(n)]


def run(ckpt: Path, tasks: Any = None, prior: Any = None, **kw: Any) -> mace.Campaign:
    tasks = targets(3) if tasks is None else tasks
    prior = Gaussian(2) if prior is None else prior
    return mace.tune_many(prior, tasks, checkpoint_dir=ckpt, progress=False, **(KW | kw))


def fingerprint(result: Any) -> str:
    """What must be equal between two runs: tuned tensors, history (but wall times), best."""
    h = []
    for p in result.model.tunable_parameters():
        h.append(p.detach().cpu().numpy().tobytes().hex())
    for name, col in sorted(result.history.to_dict().items()):
        if name != "elapsed":
            h.append(name + np.ascontiguousarray(col).tobytes().hex())
    h.append(result.best(2)[1].numpy().tobytes().hex())
    return _digest.digest(h)


def same(a: Any, b: Any) -> None:
    assert fingerprint(a) == fingerprint(b)


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` (links not followed) with the bytes of its files."""
    out: dict[str, bytes | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = b"-> " + os.readlink(p).encode()
            elif p.is_file():
                out[rel] = p.read_bytes()
            else:
                out[rel] = None
    return out


# --------------------------------------------------------------------------------------------
# Every domain's tasks resume, here and in another process
# --------------------------------------------------------------------------------------------


def domain_campaign(name: str, ckpt: str) -> mace.Campaign:
    """A two-observation campaign built as ``mace.domains.get(name)`` builds it, with a
    tiny schedule; fresh prior and task objects on every call."""
    d = mace.domains.get(name)
    obs = d.observations(2)
    prior = d.prior(obs[0]) if name == "reach" else d.prior()
    schedule = d.schedule.replace(steps=2, samples=8, resample_every=1, batch=4)
    tasks = [d.task(o) for o in obs]
    return mace.tune_many(prior, tasks, schedule=schedule, checkpoint_dir=ckpt, progress=False)


def _resume_in_another_process(root: str) -> None:  # run by test_..._in_another_process
    out = {}
    for name in DOMAINS:
        c = domain_campaign(name, str(Path(root) / name))
        out[name] = {"resumed": c.resumed, "results": [fingerprint(r) for r in c]}
    print(json.dumps(out))


@pytest.fixture(scope="module")
def domain_checkpoints(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("domains")
    first = {name: domain_campaign(name, str(root / name)) for name in DOMAINS}
    for name, c in first.items():
        assert c.completed == [0, 1] and c.resumed == [], name
    return root, {name: [fingerprint(r) for r in c] for name, c in first.items()}


@pytest.mark.parametrize("name", DOMAINS)
def test_every_domain_resumes_with_new_task_and_prior_objects(
    domain_checkpoints: tuple[Path, dict], name: str
) -> None:
    root, first = domain_checkpoints
    again = domain_campaign(name, str(root / name))
    assert again.resumed == [0, 1]
    assert [fingerprint(r) for r in again] == first[name]


def test_every_domain_resumes_in_another_process(domain_checkpoints: tuple[Path, dict]) -> None:
    root, first = domain_checkpoints
    code = (
        f"import sys; sys.path.insert(0, {str(HERE)!r}); import test_campaign_hostile as t; "
        f"t._resume_in_another_process({str(root)!r})"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in DOMAINS:
        assert out[name]["resumed"] == [0, 1], (name, proc.stderr[-2000:])
        assert out[name]["results"] == first[name], name


def test_task_digests_are_content_not_identity() -> None:
    d = mace.domains.get("reach")
    a, b = (d.task(o) for o in d.observations(2))
    a2 = d.task(d.observations(1)[0])
    assert a is not a2 and _digest.task_digest(a) == _digest.task_digest(a2)
    assert _digest.task_digest(a) != _digest.task_digest(b)
    # the robot's base pose and its URDF are part of it
    moved = mace.tasks.ReachTask(a.target, a.obstacles, mace.robots.Panda(base_position=(0, 0, 0)))
    assert _digest.task_digest(moved) != _digest.task_digest(a)
    assert mace.robots.Panda().content_digest() == mace.robots.Panda().content_digest()
    # a user's task: by its fields, whatever their order or container
    assert _digest.task_digest(Target((1.0, 2.0))) == _digest.task_digest(Target((1.0, 2.0)))
    assert _digest.task_digest(Target((1.0, 2.0))) != _digest.task_digest(Target((1.0, 2.5)))
    assert _digest.digest({"a": 1, "b": [2.0]}) == _digest.digest({"b": [2.0], "a": 1})
    assert _digest.digest({"a": 1}) != _digest.digest({"a": 1.0})
    assert _digest.digest(np.zeros(3, np.float32)) != _digest.digest(np.zeros(3, np.float64))


class LambdaTask:
    def __init__(self) -> None:
        self.fn = lambda x: x.square().sum(1)

    def score(self, x: Tensor) -> Tensor:
        return torch.exp(-self.fn(x))


class Opaque:
    pass


class OpaqueTask(Target):
    def __init__(self) -> None:
        super().__init__((0.0, 0.0))
        self.handle = object()


class DigestedLambdaTask(LambdaTask):
    def __mace_digest__(self) -> str:
        return "exp(-|x|^2)"


def test_a_task_with_no_content_of_its_own_is_refused_with_what_to_do(tmp_path: Path) -> None:
    for task, what in ((LambdaTask(), "tasks[1].fn: a lambda"), (OpaqueTask(), "tasks[1].handle")):
        with pytest.raises(
            CheckpointError, match="digest\\(\\) method \\(or __mace_digest__\\)"
        ) as e:
            run(tmp_path / "c", [Target((0.0, 0.0)), task])
        assert what in str(e.value) and "memory address" in str(e.value)
        assert not (tmp_path / "c").exists()  # refused before anything is written
    # without checkpoints it runs; with its own digest it checkpoints and resumes
    assert mace.tune_many(Gaussian(2), [LambdaTask()], progress=False, **KW).completed == [0]
    first = run(tmp_path / "d", [DigestedLambdaTask()])
    again = run(tmp_path / "d", [DigestedLambdaTask()])
    assert again.resumed == [0]
    same(first[0], again[0])


# --------------------------------------------------------------------------------------------
# A checkpoint is tied to its prior
# --------------------------------------------------------------------------------------------


class OtherGaussian(Gaussian):
    pass


def test_a_checkpoint_is_refused_on_another_prior(tmp_path: Path) -> None:
    run(tmp_path / "c")
    for other in (Gaussian(2, mean=0.5), OtherGaussian(2)):
        with pytest.raises(CheckpointError, match="the prior differ"):
            run(tmp_path / "c", prior=other)
    # the reach prior of another target: same weights, another conditioning buffer
    d = mace.domains.get("reach")
    o = d.observations(2)
    assert _digest.prior_digest(d.prior(o[0])) != _digest.prior_digest(d.prior(o[1]))
    assert _digest.prior_digest(d.prior(o[0])) == _digest.prior_digest(d.prior(o[0]))


def test_a_save_of_another_campaign_copied_in_is_tuned_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    mine, theirs = tmp_path / "mine", tmp_path / "theirs"
    first = run(mine)
    run(theirs, prior=Gaussian(2, mean=0.5))
    shutil.rmtree(mine / "obs-00001")
    shutil.copytree(theirs / "obs-00001", mine / "obs-00001")
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = run(mine)
    assert again.resumed == [0, 2]
    assert (
        "observation 1: obs-00001 holds a save of another task, prior or arguments" in caplog.text
    )
    assert "(prior differ)" in caplog.text
    same(first[1], again[1])


# --------------------------------------------------------------------------------------------
# Observation folders swapped, emptied, replaced
# --------------------------------------------------------------------------------------------


def test_another_observations_save_in_its_place_is_tuned_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ckpt = tmp_path / "c"
    first = run(ckpt)
    shutil.rmtree(ckpt / "obs-00001")
    shutil.copytree(ckpt / "obs-00000", ckpt / "obs-00001")  # a copy
    shutil.rmtree(ckpt / "obs-00002")
    (ckpt / "obs-00002").symlink_to("obs-00000")  # a link
    before = tree(ckpt / "obs-00000")
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = run(ckpt)
    assert again.resumed == [0]
    assert "observation 1: obs-00001 holds the save of observation 0" in caplog.text
    assert "observation 2: obs-00002 is a symbolic link" in caplog.text
    for a, b in zip(first, again, strict=True):
        same(a, b)
    assert tree(ckpt / "obs-00000") == before  # the link's target is untouched
    assert not (ckpt / "obs-00002").is_symlink() and (ckpt / "obs-00002").is_dir()
    assert run(ckpt).resumed == [0, 1, 2]


def test_an_unfinished_save_or_a_file_in_its_place_is_tuned_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ckpt = tmp_path / "c"
    first = run(ckpt)
    (ckpt / "obs-00000" / "result.json").unlink()  # a save without result.json
    shutil.rmtree(ckpt / "obs-00001")
    (ckpt / "obs-00001").mkdir()  # an empty folder
    shutil.rmtree(ckpt / "obs-00002")
    (ckpt / "obs-00002").write_text("not a save")  # a file
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = run(ckpt)
    assert again.resumed == [] and again.completed == [0, 1, 2]
    assert "observation 0: obs-00000 holds no result.json" in caplog.text
    assert "observation 1: obs-00001 holds no result.json" in caplog.text
    assert "observation 2: obs-00002 is not a folder" in caplog.text
    for a, b in zip(first, again, strict=True):
        same(a, b)
    assert run(ckpt).resumed == [0, 1, 2]


def test_an_edited_checkpoint_entry_is_tuned_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ckpt = tmp_path / "c"
    run(ckpt)
    entry = ckpt / "obs-00001" / "checkpoint.json"
    doc = json.loads(entry.read_text())
    doc["observation"] = 2
    entry.write_text(json.dumps(doc))
    (ckpt / "obs-00002" / "checkpoint.json").write_text("{not json")
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = run(ckpt)
    assert again.resumed == [0]
    assert "obs-00001 holds the save of observation 2 (observation differ)" in caplog.text
    assert "observation 2: its checkpoint.json cannot be read" in caplog.text


def test_fields_of_the_wrong_type_in_campaign_json_are_refused_naming_them(
    tmp_path: Path,
) -> None:
    ckpt = tmp_path / "c"
    run(ckpt)
    good = json.loads((ckpt / "campaign.json").read_text())

    def edit(doc: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
        doc = json.loads(json.dumps(doc))
        *path, last = key.split(".")
        under = doc
        for k in path:
            under = under[k]
        if value is KeyError:
            del under[last]
        else:
            under[last] = value
        return doc

    cases: list[tuple[Any, str]] = [
        (edit(good, "digests", ["a", "b"]), "digests: expected an object, got ['a', 'b']"),
        (edit(good, "digests", None), "digests: expected an object, got None"),
        (edit(good, "digests.tasks", {"0": "x"}), "digests.tasks: expected a list of strings"),
        (edit(good, "digests.tasks", [1, 2, 3]), "digests.tasks: expected a list of strings"),
        (edit(good, "digests.prior", 7), "digests.prior: expected a string, got 7"),
        (edit(good, "digests.tune arguments", KeyError), "digests.tune arguments: missing"),
        (edit(good, "tasks", "3"), "tasks: expected an integer ≥ 1, got '3'"),
        (edit(good, "tasks", True), "tasks: expected an integer ≥ 1, got True"),
        (edit(good, "seeds", [0, "1", 2]), "seeds: expected a list of integer seeds"),
        (edit(good, "seeds", {"0": 0}), "seeds: expected a list of integer seeds"),
        (edit(good, "restarts", 1.0), "restarts: expected an integer ≥ 1, got 1.0"),
        (edit(good, "arguments", KeyError), "arguments: missing"),
        (edit(good, "format", ["mace-campaign/2"]), "format: expected a string"),
        (edit(good, "format", KeyError), "format: missing"),
        (["mace-campaign/2"], "campaign.json: expected a JSON object, got ['mace-campaign/2']"),
        ("mace-campaign/2", "campaign.json: expected a JSON object"),
    ]
    for doc, words in cases:
        (ckpt / "campaign.json").write_text(json.dumps(doc))
        with pytest.raises(CheckpointError) as e:
            run(ckpt)
        assert words in str(e.value) and "campaign.json" in str(e.value), (words, str(e.value))
        assert type(e.value) is CheckpointError
    (ckpt / "campaign.json").write_text(json.dumps(good))
    assert run(ckpt).resumed == [0, 1, 2]


def test_fields_of_the_wrong_type_in_checkpoint_json_are_tuned_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ckpt = tmp_path / "c"
    first = run(ckpt, targets(6))
    edits = {
        1: ("observation", "1"),
        2: ("seed", [2]),
        3: ("result.json", "0" * 63),
        4: ("task", {"digest": "x"}),
        5: ("prior", None),
    }
    for i, (key, value) in edits.items():
        entry = ckpt / f"obs-{i:05d}" / "checkpoint.json"
        doc = json.loads(entry.read_text())
        doc[key] = value
        entry.write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        again = run(ckpt, targets(6))
    assert again.resumed == [0]
    for i, (key, _) in edits.items():
        assert f"observation {i}: its checkpoint.json is damaged or was edited ({key}:" in (
            caplog.text
        )
    for a, b in zip(first, again, strict=True):
        same(a, b)


# --------------------------------------------------------------------------------------------
# Links never make mace write outside the folder
# --------------------------------------------------------------------------------------------


def test_links_in_the_folder_never_make_mace_write_outside_it(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "victim.txt").write_text("keep me")
    (outside / "obs").mkdir()
    (outside / "obs" / "result.json").write_text("{}")
    (outside / "old").mkdir()
    (outside / "old" / "precious").write_text("keep me too")
    ckpt = tmp_path / "c"
    ckpt.mkdir()
    (ckpt / ".lock").symlink_to(outside / "lock-target")
    (ckpt / ".campaign.json.tmp").symlink_to(outside / "victim.txt")
    before = tree(outside)
    first = run(ckpt)
    assert tree(outside) == before
    # links planted in a checkpoint that exists
    for name in ("obs-00001", "obs-00002"):
        shutil.rmtree(ckpt / name)
    (ckpt / "obs-00001").symlink_to(outside / "obs")
    (ckpt / "obs-00002").symlink_to(outside / "victim.txt")
    (ckpt / ".old-obs-00001-0123456789ab").symlink_to(outside / "old")
    (ckpt / ".staging-obs-00002-0123456789ab").symlink_to(outside / "old")
    (ckpt / ".lock").unlink()
    (ckpt / ".lock").symlink_to(outside / "victim.txt")
    again = run(ckpt)
    assert again.resumed == [0]
    for a, b in zip(first, again, strict=True):
        same(a, b)
    assert tree(outside) == before
    assert not any(p.is_symlink() for p in ckpt.iterdir())


def test_a_linked_campaign_json_is_refused(tmp_path: Path) -> None:
    ckpt = tmp_path / "c"
    run(ckpt)
    (ckpt / "campaign.json").rename(tmp_path / "elsewhere.json")
    (ckpt / "campaign.json").symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(CheckpointError, match="campaign.json: is a symbolic link"):
        run(ckpt)


# --------------------------------------------------------------------------------------------
# Drivers killed at any moment; two drivers on one folder
# --------------------------------------------------------------------------------------------


def test_leftovers_of_a_killed_driver_are_cleaned(tmp_path: Path) -> None:
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / ".campaign.json.tmp").write_text('{"format": "mace-campai')  # killed mid-write
    (fresh / ".lock").write_text("12345\n")  # the lock of a dead driver
    assert run(fresh).completed == [0, 1, 2]
    assert not (fresh / ".campaign.json.tmp").exists()

    ckpt = tmp_path / "c"
    first = run(ckpt)
    (ckpt / ".campaign.json.tmp").write_text("{}")
    for stale in (".staging-obs-00001-0123456789ab", "..staging-obs-00001-ab.tmp-x1",
                  ".old-obs-00002-0123456789ab", ".obs-00002.old-1234abcd",
                  ".obs-00001.tmp-5678"):  # fmt: skip
        shutil.copytree(ckpt / "obs-00000", ckpt / stale)
    shutil.rmtree(ckpt / "obs-00002")
    again = run(ckpt)
    assert again.resumed == [0, 1]
    same(first[2], again[2])
    assert sorted(p.name for p in ckpt.iterdir()) == [
        ".lock", "campaign.json", "obs-00000", "obs-00001", "obs-00002"
    ]  # fmt: skip


def test_a_second_driver_on_the_folder_is_refused_naming_the_first(tmp_path: Path) -> None:
    ckpt = tmp_path / "c"
    run(ckpt)
    with open(ckpt / ".lock", "r+") as held:  # another driver (another open file) holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242\n")
        held.flush()
        with pytest.raises(CheckpointError, match=r"is in use by another campaign \(pid 4242"):
            run(ckpt)
    assert run(ckpt).resumed == [0, 1, 2]  # released with the file


def test_drivers_racing_for_one_folder_never_collide(tmp_path: Path) -> None:
    """Eight drivers (threads: each opens the lock on its own) start on one new folder at
    once: each either runs or is refused with a CheckpointError; nothing raw, nothing left."""
    ckpt = tmp_path / "c"
    outcomes: list[Any] = []
    barrier = threading.Barrier(8)

    def driver() -> None:
        barrier.wait()
        try:
            outcomes.append(run(ckpt, targets(2)))
        except CheckpointError as e:
            outcomes.append(e)
        except BaseException as e:  # noqa: BLE001 - the test reports it
            outcomes.append(e)

    threads = [threading.Thread(target=driver) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(outcomes) == 8
    ran = [c for c in outcomes if isinstance(c, mace.Campaign)]
    refused = [e for e in outcomes if isinstance(e, CheckpointError)]
    assert len(ran) + len(refused) == 8, [e for e in outcomes if not isinstance(e, mace.Campaign)]
    messages = [str(e) for e in refused]
    assert ran and all("is in use by another campaign (pid" in m for m in messages), messages
    assert sorted(p.name for p in ckpt.iterdir()) == [
        ".lock", "campaign.json", "obs-00000", "obs-00001"
    ]  # fmt: skip
    assert run(ckpt, targets(2)).resumed == [0, 1]


DRIVER = """
import sys, time, torch, mace
from mace.models import Gaussian
class Slow:
    def __init__(self, c): self.c = torch.tensor(c)
    def score(self, x):
        time.sleep(0.05)
        return torch.exp(-((x - self.c) ** 2).sum(1))
tasks = [Slow((0.1 * i, 0.0)) for i in range(4)]
c = mace.tune_many(Gaussian(2), tasks, checkpoint_dir=sys.argv[1], progress=False,
                   steps=30, samples=16, resample_every=2, quantile=0.25, lr=0.05)
print(c.completed, c.resumed)
"""


def test_a_killed_driver_holds_the_folder_until_it_dies(tmp_path: Path) -> None:
    ckpt = tmp_path / "c"
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(ckpt)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not list(ckpt.glob("obs-*/checkpoint.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.05)
        # a second driver, whatever its arguments, is refused while the first runs
        with pytest.raises(CheckpointError, match=f"in use by another campaign \\(pid {proc.pid} "):
            run(ckpt)
    finally:
        proc.kill()  # kill -9, mid-campaign
        proc.wait()
    done = sorted(p.parent.name for p in ckpt.glob("obs-*/checkpoint.json"))
    assert 1 <= len(done) < 4
    again = subprocess.run(
        [sys.executable, "-c", DRIVER, str(ckpt)], capture_output=True, text=True, timeout=300
    )
    assert again.returncode == 0, again.stderr[-3000:]
    completed, resumed = again.stdout.strip().splitlines()[-1].split("] [")
    assert completed == "[0, 1, 2, 3" and len(resumed.strip("]").split(",")) >= len(done)


# --------------------------------------------------------------------------------------------
# A full disk
# --------------------------------------------------------------------------------------------


def test_a_full_disk_is_a_clear_error_that_keeps_the_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ckpt = tmp_path / "c"
    real = _saves.save_result
    calls = []

    def full_after_one(result: Any, path: Any, base: Any = None) -> Any:
        calls.append(path)
        if len(calls) > 1:
            Path(path).mkdir()  # a half-written save
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(result, path, base=base)

    monkeypatch.setattr(_saves, "save_result", full_after_one)
    with pytest.raises(CheckpointError) as e:
        run(ckpt, targets(4))
    msg = str(e.value)
    assert str(ckpt) in msg and "[Errno 28]" in msg and "ENOSPC" in msg
    assert (
        "cannot save observation 1" in msg and "tuned so far are in this error's .campaign" in msg
    )
    c = e.value.campaign
    assert c is not None and c.interrupted and c.completed == [0, 1] and len(c) == 4
    assert isinstance(e.value, mace.InputError)
    assert sorted(p.name for p in ckpt.iterdir()) == [".lock", "campaign.json", "obs-00000"]
    monkeypatch.setattr(_saves, "save_result", real)
    again = run(ckpt, targets(4))
    assert again.resumed == [0] and again.completed == [0, 1, 2, 3]
    same(c[1], again[1])


FSIZE_DRIVER = """
import resource, signal, sys, mace, torch
from mace.models import Gaussian
from mace.campaign import CheckpointError
sys.path.insert(0, sys.argv[1])
from test_campaign_hostile import KW, targets
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
for folder, limit in zip(sys.argv[2::2], sys.argv[3::2]):
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(limit), resource.RLIM_INFINITY))
    try:
        mace.tune_many(Gaussian(2), targets(2), checkpoint_dir=folder, progress=False, **KW)
    except CheckpointError as e:
        print("REFUSED", e, "|", e.campaign.completed if e.campaign else None)
"""


def test_a_file_size_limit_is_a_clear_error(tmp_path: Path) -> None:
    """A real limit (RLIMIT_FSIZE, SIGXFSZ ignored): writes fail with EFBIG, as they fail
    with ENOSPC on a full disk (torch.save writes through an open file, so it fails with the
    errno too)."""
    tiny, small = tmp_path / "tiny", tmp_path / "small"
    proc = subprocess.run(
        [sys.executable, "-c", FSIZE_DRIVER, str(HERE), str(tiny), "200", str(small), "1800"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [x for x in proc.stdout.splitlines() if x.startswith("REFUSED")]
    assert len(lines) == 2, proc.stdout
    # 200 bytes: campaign.json itself cannot be written: nothing tuned, nothing left behind
    assert lines[0].startswith(f"REFUSED checkpoint_dir: {str(tiny)!r}: cannot write campaign.json")
    assert "[Errno 27] File too large (EFBIG)" in lines[0] and lines[0].endswith("| None")
    # 1800 bytes: the first save fails: its result is kept in the error
    assert lines[1].startswith(f"REFUSED checkpoint_dir: {str(small)!r}: cannot save observation 0")
    assert "[Errno 27] File too large (EFBIG)" in lines[1] and lines[1].endswith("| [0]")
    for folder in (tiny, small):
        assert sorted(p.name for p in folder.iterdir() if p.name.startswith(".")) == [".lock"]


# --------------------------------------------------------------------------------------------
# Older checkpoints
# --------------------------------------------------------------------------------------------


def test_a_checkpoint_of_the_first_format_is_refused_saying_why(tmp_path: Path) -> None:
    ckpt = tmp_path / "c"
    run(ckpt)
    doc = json.loads((ckpt / "campaign.json").read_text())
    doc["format"] = "mace-campaign/1"
    (ckpt / "campaign.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="format 'mace-campaign/1', now 'mace-campaign/2'"):
        run(ckpt)
    (ckpt / "campaign.json").write_text("[" * 100_000)
    with pytest.raises(CheckpointError, match="campaign.json: expected"):
        run(ckpt)
