"""Hostile files handed to mace's loaders (issue 19, parts 2 and 3).

Every crafted save, weights file and training checkpoint below must be refused with a
:class:`mace.FormatError` that names the file (and the field), quickly and in bounded
memory: no module it names is imported, no code it carries runs, no raw exception escapes,
and torch's advice to load with ``weights_only=False`` never reaches the message. The saves
are crafted consistently (their checksums recomputed), as an attacker would.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import pickle
import shutil
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor

import mace
from mace import _trainloop, _weights
from mace.errors import FormatError, InputError
from mace.inference import saves as _saves
from mace.models import Gaussian, LatentPriorVAE, PointCloudVAE
from mace.models.autoregressive import AutoregressiveIK
from mace.models.cvae import ContactCVAE

KW: dict[str, Any] = dict(steps=4, samples=16, resample_every=2, quantile=0.25, lr=0.05)


class Target:
    def score(self, x: Any) -> Tensor:
        points = x.points.flatten(1)[:, :2] if hasattr(x, "points") else x
        return torch.exp(-(points**2).sum(1))


def refused(call: Callable[[], Any], *names: str) -> FormatError:
    """``call()`` raises FormatError naming each of ``names``, fast, without torch's advice."""
    t0 = time.perf_counter()
    with pytest.raises(FormatError) as info:
        call()
    assert time.perf_counter() - t0 < 2.0
    message = str(info.value)
    for name in names:
        assert name in message, (name, message)
    assert "weights_only" not in message and "add_safe_globals" not in message, message
    return info.value


# --------------------------------------------------------------------------------------------
# Crafted TuneResult saves
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saves(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("saves")
    plain = mace.tune(Gaussian(2), Target(), progress=False, **KW).save(root / "plain")
    subset = mace.tune(
        Gaussian(2), Target(), method="subset", level=0.9, progress=False,
        **{**KW, "resample_every": 1},
    ).save(root / "subset")  # fmt: skip
    return {"plain": plain, "subset": subset}


def copy_of(saves: dict[str, Path], tmp_path: Path, which: str = "plain") -> Path:
    d = tmp_path / which
    shutil.copytree(saves[which], d)
    return d


def craft(
    d: Path,
    meta: Callable[[dict[str, Any]], Any] | None = None,
    state: Callable[[dict[str, Any]], Any] | None = None,
    raw_state: bytes | None = None,
) -> Path:
    """Edit a save and recompute its checksums, so that only the checks of content stop it."""
    if state is not None:
        s = torch.load(d / "state.pt", weights_only=True)
        state(s)
        torch.save(s, d / "state.pt")
    if raw_state is not None:
        (d / "state.pt").write_bytes(raw_state)
    m = json.loads((d / "result.json").read_text())
    if meta is not None:
        meta(m)
    files = m.get("files")
    if isinstance(files, dict):
        for name in list(files):
            if name in ("state.pt", "history.npz") and (d / name).is_file():
                files[name] = hashlib.sha256((d / name).read_bytes()).hexdigest()
    m.pop("checksum", None)
    m["checksum"] = _saves.meta_checksum(m)
    (d / "result.json").write_text(json.dumps(m))
    return d


def setter(key: str, value: Any, under: str | None = None) -> Callable[[dict[str, Any]], None]:
    """An edit setting ``doc[under][key]`` (``doc[key]`` without ``under``) to ``value``."""

    def edit(doc: dict[str, Any]) -> None:
        (doc[under] if under else doc)[key] = value

    return edit


def load(d: Path) -> Any:
    return mace.TuneResult.load(d, Gaussian(2))


class Evil:
    """Pickles to a call that would write ``marker`` if it ever ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> Any:
        return (os.system, (f"touch {self.marker}",))


# -- part 2: sample types come only from mace's registry, nothing is imported ---------------


def test_a_save_naming_another_module_imports_nothing(
    saves: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marker = tmp_path / "ran"
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "mace_evil_sample_mod.py").write_text(
        f"import pathlib\npathlib.Path({str(marker)!r}).write_text('ran')\n"
        "import dataclasses\n@dataclasses.dataclass\nclass S:\n    x: object = None\n"
    )
    monkeypatch.syspath_prepend(str(lib))
    monkeypatch.chdir(lib)  # importable from the cwd too
    sys.modules.pop("this", None)
    load(saves["plain"])  # warm: what reading a save imports on first use (zip codecs)
    kinds = [
        "dataclass:this:s",
        "dataclass:mace_evil_sample_mod:S",
        "dataclass:os:system",
        "dataclass:os.path:join",
        "dataclass:mace.models.vae:PosteriorCache",
        "dataclass:mace.models.vae:LatentSamples.cat",
        "dataclass:builtins:eval",
        "pickle",
        "tensor:evil",
    ]
    for i, kind in enumerate(kinds):
        d = craft(copy_of(saves, tmp_path / f"k{i}"), meta=setter("best_samples_kind", kind))
        before = set(sys.modules)
        e = refused(lambda d=d: load(d), "result.json", "best_samples")
        assert set(sys.modules) == before, set(sys.modules) - before
        assert "never imports" in str(e)
    # the subset population's kind too
    d = craft(
        copy_of(saves, tmp_path / "pop", "subset"),
        meta=lambda m: m["subset"].update(population_kind="dataclass:mace_evil_sample_mod:S"),
    )
    before = set(sys.modules)
    refused(lambda: load(d), "result.json", "population")
    assert set(sys.modules) == before
    assert "mace_evil_sample_mod" not in sys.modules and "this" not in sys.modules
    assert not marker.exists()


def test_latent_samples_still_round_trip_through_the_registry(tmp_path: Path) -> None:
    torch.manual_seed(0)
    vae = PointCloudVAE(
        latent_dim=4, num_points=16, encoder_channels=(8,), encoder_hidden=8, decoder_channels=(16,)
    )
    result = mace.tune(LatentPriorVAE(vae), Target(), progress=False, **KW)
    path = result.save(tmp_path / "run")
    meta = json.loads((path / "result.json").read_text())
    assert meta["best_samples_kind"] == "dataclass:mace.models.vae:LatentSamples"  # v1 spelling
    loaded = mace.TuneResult.load(path, LatentPriorVAE(vae))
    (a, sa), (b, sb) = loaded.best(3), result.best(3)
    assert type(a).__name__ == "LatentSamples"
    assert torch.equal(a.points, b.points) and torch.equal(a.z, b.z) and torch.equal(sa, sb)
    # a crafted LatentSamples of the wrong shapes is refused, not rebuilt
    bad = craft(
        Path(shutil.copytree(path, tmp_path / "bad")),
        state=lambda s: s["best_samples"].update(z=torch.zeros(2, 4, 4)),
    )
    refused(lambda: mace.TuneResult.load(bad, LatentPriorVAE(vae)), "state.pt", "best_samples.z")


def test_other_batch_objects_are_saved_as_their_scores_only(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass
    class Mine:
        x: Tensor

    kind, packed = _saves.pack_samples(Mine(torch.zeros(3, 2)))
    assert kind is None and packed is None


@dataclasses.dataclass
class UserSamples:
    """A user's own batch type: two tensor fields, one row per sample."""

    x: Tensor
    tag: Tensor

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: Any) -> UserSamples:
        return UserSamples(self.x[i], self.tag[i])


class UserModel(Gaussian):
    def sample(self, n: int) -> UserSamples:  # type: ignore[override]
        x = super().sample(n)
        return UserSamples(x, torch.arange(len(x), dtype=torch.float64)[:, None])

    def log_prob(self, s: Any) -> Tensor:
        return super().log_prob(s.x)


class UserTarget:
    def score(self, s: UserSamples) -> Tensor:
        return torch.exp(-(s.x**2).sum(1))


def _user_run(tmp_path: Path) -> tuple[Any, Path]:
    torch.manual_seed(0)
    result = mace.tune(UserModel(2), UserTarget(), progress=False, **KW)
    return result, result.save(tmp_path / "run")


@pytest.fixture
def registered(monkeypatch: pytest.MonkeyPatch) -> str:
    """UserSamples registered for one test (the registry restored after it)."""
    monkeypatch.setattr(_saves, "SAMPLE_TYPES", dict(_saves.SAMPLE_TYPES))
    monkeypatch.setattr(_saves, "_REGISTERED", dict(_saves._REGISTERED))
    assert mace.register_sample_type(UserSamples) is UserSamples
    return _saves.sample_kind(UserSamples)


def test_a_registered_user_dataclass_round_trips_best(registered: str, tmp_path: Path) -> None:
    result, path = _user_run(tmp_path)
    meta = json.loads((path / "result.json").read_text())
    assert meta["best_samples_kind"] == registered == f"dataclass:{__name__}:UserSamples"
    loaded = mace.TuneResult.load(path, UserModel(2))
    (a, sa), (b, sb) = loaded.best(3), result.best(3)
    assert type(a) is UserSamples
    assert torch.equal(a.x, b.x) and torch.equal(a.tag, b.tag) and torch.equal(sa, sb)
    mace.register_sample_type(UserSamples)  # again: nothing changes
    # crafted fields: missing, extra, rows that differ, a non-tensor
    edits: list[tuple[Callable[[dict[str, Any]], Any], str]] = [
        (lambda s: s["best_samples"].pop("tag"), "expected the fields x, tag"),
        (lambda s: s["best_samples"].update(extra=torch.zeros(3)), "expected the fields x, tag"),
        (lambda s: s["best_samples"].update(tag=torch.zeros(99, 1)), "one per sample"),
    ]
    for i, (edit, words) in enumerate(edits):
        bad = craft(Path(shutil.copytree(path, tmp_path / f"bad{i}")), state=edit)
        refused(lambda bad=bad: mace.TuneResult.load(bad, UserModel(2)), "state.pt", words)


def test_register_sample_type_refuses_what_it_cannot_rebuild() -> None:
    from mace.models.vae import LatentSamples

    @dataclasses.dataclass
    class NoInit:
        x: Tensor
        y: Tensor = dataclasses.field(init=False, default=None)  # type: ignore[assignment]

    @dataclasses.dataclass
    class Empty:
        pass

    for cls, words in [
        (LatentSamples, "mace's own"),
        (NoInit, "'y' is not an __init__ argument"),
        (Empty, "no fields"),
        (Evil, "expected a dataclass type"),
        (UserSamples(torch.zeros(1), torch.zeros(1)), "expected a dataclass type"),
    ]:
        with pytest.raises(InputError, match=words):
            mace.register_sample_type(cls)  # type: ignore[arg-type]
    assert "dataclass:mace.models.vae:LatentSamples" in _saves.SAMPLE_TYPES


def test_a_registered_type_holding_no_tensor_is_refused_at_save(registered: str) -> None:
    with pytest.raises(InputError, match="samples.tag: expected a tensor"):
        _saves.pack_samples(UserSamples(torch.zeros(3, 2), "no tensor"))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="samples.tag: expected 3 rows"):
        _saves.pack_samples(UserSamples(torch.zeros(3, 2), torch.zeros(2)))


def test_an_unregistered_user_dataclass_is_refused_without_import(
    registered: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, path = _user_run(tmp_path)
    # the loading process did not register it (and the module the save names is not imported)
    monkeypatch.setattr(_saves, "SAMPLE_TYPES", {
        k: f for k, f in _saves.SAMPLE_TYPES.items() if k != registered
    })  # fmt: skip
    monkeypatch.setattr(_saves, "_REGISTERED", {})
    d = craft(
        Path(shutil.copytree(path, tmp_path / "other")),
        meta=setter("best_samples_kind", "dataclass:mace_user_mod_never_imported:UserSamples"),
    )
    for p in (path, d):
        before = set(sys.modules)
        e = refused(
            lambda p=p: mace.TuneResult.load(p, UserModel(2)),
            "result.json",
            "best_samples",
            "call mace.register_sample_type(UserSamples) before loading",
        )
        assert "never imports" in str(e)
        assert set(sys.modules) == before, set(sys.modules) - before
    assert "mace_user_mod_never_imported" not in sys.modules


# -- part 3: state.pt --------------------------------------------------------------------------


def _zip_pickle(obj_bytes: bytes) -> bytes:
    """A torch-like zip archive whose data.pkl is ``obj_bytes``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", obj_bytes)
        z.writestr("archive/version", "3\n")
        z.writestr("archive/byteorder", "little")
    return buf.getvalue()


def test_pickled_and_legacy_state_files_run_nothing(saves: dict[str, Path], tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    legacy = io.BytesIO()
    torch.save({"model": {}}, legacy, _use_new_zipfile_serialization=False)
    evil_zip = io.BytesIO()
    torch.save({"model": {}, "x": Evil(marker)}, evil_zip)
    deflated = io.BytesIO()
    with zipfile.ZipFile(deflated, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("archive/data.pkl", b"\0" * 100_000)
    payloads = {
        "raw pickle": pickle.dumps(Evil(marker)),
        "legacy torch": legacy.getvalue(),
        "zip with a GLOBAL": evil_zip.getvalue(),
        "zip naming 'this'": _zip_pickle(b"cthis\ns\n."),
        "deflated zip": deflated.getvalue(),
        "random bytes": os.urandom(300),
        "empty": b"",
    }
    sys.modules.pop("this", None)
    before = set(sys.modules)
    for i, (what, data) in enumerate(payloads.items()):
        d = craft(copy_of(saves, tmp_path / f"s{i}"), raw_state=data)
        e = refused(lambda d=d: load(d), "state.pt", "not a readable torch file")
        assert e.path == str(d / "state.pt"), what
    assert not marker.exists() and "this" not in sys.modules
    assert {m for m in set(sys.modules) - before if not m.startswith("torch")} == set()


@pytest.mark.parametrize(
    ("field", "value", "names"),
    [
        ("best_scores", [0.5, 0.2], ("best_scores", "1-D float tensor")),
        ("best_scores", torch.zeros(2, 2), ("best_scores",)),
        ("best_scores", torch.zeros(3), ("best_scores", "one per saved sample")),
        ("best_scores", "<drop>", ("best_scores",)),
        ("model", 7, ("model", "dict")),
        ("model", {1: torch.zeros(2)}, ("model",)),
        ("model", {"mean": [0.0, 0.0]}, ("model",)),
        ("best_samples", [[0.0, 0.0]], ("best_samples", "tensor")),
        ("best_samples", torch.tensor(3.0), ("best_samples",)),
        ("best_samples", {"points": torch.zeros(2)}, ("best_samples",)),
        ("<state>", [1, 2], ("state.pt", "expected a dict")),
    ],
)
def test_state_fields_of_the_wrong_type(
    saves: dict[str, Path], tmp_path: Path, field: str, value: Any, names: tuple[str, ...]
) -> None:
    d = copy_of(saves, tmp_path)
    if field == "<state>":
        buf = io.BytesIO()
        torch.save(value, buf)
        craft(d, raw_state=buf.getvalue())
    else:
        craft(d, state=lambda s: s.pop(field) if value == "<drop>" else s.__setitem__(field, value))
    model = Gaussian(2)
    refused(lambda: mace.TuneResult.load(d, model), "state.pt", *names)
    assert torch.equal(model.mean, torch.zeros(2))  # untouched


def test_model_tensors_of_another_kind_of_dtype(saves: dict[str, Path], tmp_path: Path) -> None:
    for i, value in enumerate([torch.zeros(2, dtype=torch.complex64), torch.zeros(2).int()]):
        d = craft(copy_of(saves, tmp_path / f"t{i}"), state=setter("mean", value, "model"))
        model = Gaussian(2)
        with pytest.raises(InputError, match="^model: .*mean is torch.float32"):
            mace.TuneResult.load(d, model)
        assert torch.equal(model.mean, torch.zeros(2))


def test_population_fields_of_the_wrong_type(saves: dict[str, Path], tmp_path: Path) -> None:
    for i, (key, value) in enumerate(
        [("population", [1.0]), ("population_scores", [1.0]), ("population_scores", torch.zeros(1))]
    ):
        d = craft(copy_of(saves, tmp_path / f"p{i}", "subset"), state=setter(key, value))
        refused(lambda d=d: load(d), "state.pt", key)
    assert load(saves["subset"]).population is not None


@pytest.mark.parametrize("what", ["directory", "fifo", "missing", "symlink to /dev/zero"])
def test_state_file_that_is_not_a_regular_file(
    saves: dict[str, Path], tmp_path: Path, what: str
) -> None:
    d = copy_of(saves, tmp_path)
    (d / "state.pt").unlink()
    if what == "directory":
        (d / "state.pt").mkdir()
    elif what == "fifo":
        os.mkfifo(d / "state.pt")
    elif what.startswith("symlink"):
        if not os.path.exists("/dev/zero"):
            pytest.skip("no /dev/zero")
        (d / "state.pt").symlink_to("/dev/zero")
    word = {"directory": "a directory", "fifo": "FIFO", "missing": "missing"}.get(what, "device")
    refused(lambda: load(d), "state.pt", word)


# -- part 3: result.json -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "names"),
    [
        (lambda m: m.update(best_samples_kind=None, best_samples_saved=False),
         ("best_samples_kind", "got null")),
        (lambda m: m.update(best_samples_kind=None, best_samples_saved=None),
         ("best_samples_saved",)),
        (lambda m: m.update(timings=[1.0]), ("timings", "an object")),
        (lambda m: m.update(timings={"total": "fast"}), ("timings", "numbers")),
        (lambda m: m.update(config=3), ("config",)),
        (lambda m: m.update(method="evil"), ("method",)),
        (lambda m: m.update(method=["mace"]), ("method",)),
        (lambda m: m.update(interrupted="no"), ("interrupted",)),
        (lambda m: m.update(best_keep=0), ("best_keep",)),
        (lambda m: m.update(best_keep=True), ("best_keep",)),
        (lambda m: m.update(model_state_partial="yes"), ("model_state_partial",)),
        (lambda m: m.update(restarts=[1, 2]), ("restarts[0]",)),
        (lambda m: m.update(subset=[]), ("subset",)),
        (lambda m: m.update(format_version=True), ("format_version",)),
        (lambda m: m.update(format_version=1.0), ("format_version",)),
        (lambda m: m.update(format_version={"a": [1] * 1000}), ("format_version",)),
        (lambda m: m.pop("model_state"), ("model_state", "missing")),
        (lambda m: m.update(model_state="pickle"), ("model_state",)),
    ],
)  # fmt: skip
def test_meta_fields_of_the_wrong_type(
    saves: dict[str, Path], tmp_path: Path, edit: Callable[[dict[str, Any]], Any], names: Any
) -> None:
    d = craft(copy_of(saves, tmp_path), meta=edit)
    e = refused(lambda: load(d), *names)
    assert len(str(e)) < 600


def test_subset_meta_fields_of_the_wrong_type(saves: dict[str, Path], tmp_path: Path) -> None:
    for i, (key, value) in enumerate(
        [("levels", "high"), ("levels", [None]), ("reached", "yes"), ("message", 3),
         ("simulations", 1.5), ("probability", "p"), ("population_kind", 3),
         ("model_check", 3), ("model_check", {"spread": "x"}),
         ("model_check", {"rounds": [[1.0, "x"]]}), ("model_check", {"rounds": [[1.0]]})]
    ):  # fmt: skip
        d = craft(copy_of(saves, tmp_path / f"m{i}", "subset"), meta=setter(key, value, "subset"))
        refused(lambda d=d: load(d), "result.json", f"subset.{key}")


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("[" * 100_000 + "]" * 100_000, ("nesting",)),
        ('{"format_version": 1, "x": ' + "[" * 100_000 + "]" * 100_000 + "}", ("nesting",)),
        ('{"format_version": ' + "7" * 5000 + "}", ("digits",)),
        ('{"format_version": 1, "format_version": 1}', ("twice",)),
        ("\xff\xfe not utf-8", ("UTF-8",)),
        ("[1, 2]", ("JSON object",)),
        ("{", ("not valid JSON",)),
    ],
)
def test_meta_documents_that_are_hostile(
    saves: dict[str, Path], tmp_path: Path, text: str, names: Any
) -> None:
    d = copy_of(saves, tmp_path)
    (d / "result.json").write_bytes(text.encode("latin-1"))
    refused(lambda: load(d), "result.json", *names)


@pytest.mark.parametrize("what", ["directory", "fifo", "oversized"])
def test_meta_file_that_is_not_a_plain_document(
    saves: dict[str, Path], tmp_path: Path, what: str
) -> None:
    d = copy_of(saves, tmp_path)
    (d / "result.json").unlink()
    if what == "directory":
        (d / "result.json").mkdir()
    elif what == "fifo":
        os.mkfifo(d / "result.json")
    else:
        with open(d / "result.json", "wb") as f:  # sparse: no disk used
            f.truncate(_saves.MAX_META_BYTES + 1)
    refused(lambda: load(d), "result.json", {"fifo": "FIFO"}.get(what, "a"))


# -- part 3: the "files" mapping ----------------------------------------------------------------


def test_listed_files_stay_inside_the_save_and_are_bounded(
    saves: dict[str, Path], tmp_path: Path
) -> None:
    digest = "0" * 64
    outside = tmp_path / "outside.bin"
    outside.write_bytes(b"secret")
    names = ["../outside.bin", str(outside), "/etc/passwd", "a/b", "..", ".", "", "x\x00y",
             "result.json", "a\nb"]  # fmt: skip
    for i, name in enumerate(names):
        d = craft(copy_of(saves, tmp_path / f"n{i}"), meta=setter(name, digest, "files"))
        refused(lambda d=d: load(d), "result.json", "files", "plain names")
    for i, value in enumerate([3, "abc", "G" * 64, None, ["x"]]):
        d = craft(copy_of(saves, tmp_path / f"v{i}"), meta=setter("extra", value, "files"))
        refused(lambda d=d: load(d), "result.json", "files['extra']", "SHA-256")
    many = {f"f{i}": digest for i in range(40)}
    d = craft(copy_of(saves, tmp_path / "many"), meta=lambda m: m["files"].update(many))
    refused(lambda: load(d), "result.json", "files", "at most")
    d = craft(copy_of(saves, tmp_path / "notdict"), meta=lambda m: m.update(files=["state.pt"]))
    refused(lambda: load(d), "result.json", "files")
    # a listed file that is huge (sparse: no disk used), a FIFO, a directory, missing
    for name, word in (("huge", "bytes"), ("fifo", "FIFO"), ("dir", "a directory"),
                       ("gone", "missing")):  # fmt: skip
        case = copy_of(saves, tmp_path / f"kind-{name}")
        if name == "huge":
            with open(case / name, "wb") as f:
                f.truncate(_saves.MAX_FILE_BYTES + 1)
        elif name == "fifo":
            os.mkfifo(case / name)
        elif name == "dir":
            (case / name).mkdir()
        craft(case, meta=setter(name, digest, "files"))
        refused(lambda c=case: load(c), name, word)


# -- part 3: history.npz ---------------------------------------------------------------------------


def _npz(**arrays: Any) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_hostile_history_files(saves: dict[str, Path], tmp_path: Path) -> None:
    with np.load(saves["plain"] / "history.npz") as npz:
        good = {k: npz[k] for k in npz.files}
    huge_header = io.BytesIO()
    with zipfile.ZipFile(huge_header, "w") as z:
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
        )
        z.writestr("step.npy", b"\x93NUMPY\x01\x00" + header.getvalue()[8:] + b"\0" * 64)
    deflated = io.BytesIO()
    np.savez_compressed(deflated, **good)
    cases = {
        "an object column": _npz(**{**good, "mean": np.array([{"a": 1}] * len(good["mean"]))}),
        "a 2-D column": _npz(**{**good, "mean": np.zeros((len(good["mean"]), 2))}),
        "an unknown entry": _npz(**good, evil=np.zeros(1)),
        "a string column": _npz(**{**good, "loss": np.array(["x"] * len(good["loss"]))}),
        "a short column": _npz(**{**good, "loss": np.zeros(1)}),
        "a header claiming 10**12 rows": huge_header.getvalue(),
        "compressed entries": deflated.getvalue(),
        "not a zip": b"\x93NUMPY",
    }
    for i, data in enumerate(cases.values()):
        d = copy_of(saves, tmp_path / f"h{i}")
        (d / "history.npz").write_bytes(data)
        craft(d)
        refused(lambda d=d: load(d), "history.npz")


def test_the_refusals_above_leave_good_saves_loading(saves: dict[str, Path]) -> None:
    for which in ("plain", "subset"):
        loaded = load(saves[which])
        assert len(loaded.history) > 0 and loaded.best(2)[1].shape == (2,)


# --------------------------------------------------------------------------------------------
# Weights files: PointCloudVAE / ContactCVAE / AutoregressiveIK.load and the priors
# --------------------------------------------------------------------------------------------


def _vae() -> PointCloudVAE:
    torch.manual_seed(0)
    return PointCloudVAE(
        latent_dim=4, num_points=16, encoder_channels=(8,), encoder_hidden=8, decoder_channels=(16,)
    )


def _cvae() -> ContactCVAE:
    torch.manual_seed(0)
    return ContactCVAE(
        fingers=2, latent_dim=4, num_points=16, encoder_channels=(8,), encoder_hidden=8,
        decoder_channels=(16,), condition_hidden=(8,),
    )  # fmt: skip


def _ik() -> AutoregressiveIK:
    torch.manual_seed(0)
    return AutoregressiveIK([-1.0, -1.0], [1.0, 1.0], hidden=8, layers=1)


MODELS = {"vae": (PointCloudVAE, _vae), "cvae": (ContactCVAE, _cvae), "ik": (AutoregressiveIK, _ik)}


def _payload(make: Callable[[], Any], tmp_path: Path) -> dict[str, Any]:
    path = make().export(tmp_path / "good.pt", int8=True)
    return torch.load(path, weights_only=True)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_weights_files_that_are_not_plain_files(model: str, tmp_path: Path) -> None:
    cls, make = MODELS[model]
    marker = tmp_path / "ran"
    legacy = io.BytesIO()
    torch.save(_payload(make, tmp_path), legacy, _use_new_zipfile_serialization=False)
    evil_zip = io.BytesIO()
    torch.save({"format": "x", "x": Evil(marker)}, evil_zip)
    files = {
        "pickle.pt": pickle.dumps(Evil(marker)),
        "legacy.pt": legacy.getvalue(),
        "global.pt": evil_zip.getvalue(),
        "this.pt": _zip_pickle(b"cthis\ns\n."),
        "random.pt": os.urandom(200),
    }
    sys.modules.pop("this", None)
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        refused(lambda n=name: cls.load(tmp_path / n), name, "not a readable torch file")
    assert not marker.exists() and "this" not in sys.modules
    (tmp_path / "dir.pt").mkdir()
    os.mkfifo(tmp_path / "fifo.pt")
    refused(lambda: cls.load(tmp_path / "dir.pt"), "dir.pt", "a directory")
    refused(lambda: cls.load(tmp_path / "fifo.pt"), "fifo.pt", "FIFO")
    refused(lambda: cls.load(tmp_path / "nowhere.pt"), "nowhere.pt", "missing")


def _edits(kind: str) -> list[tuple[str, Callable[[dict[str, Any]], Any], tuple[str, ...]]]:
    big = {"vae": "num_points", "cvae": "num_points", "ik": "hidden"}[kind]

    def int8(p: dict[str, Any]) -> None:  # scales that would broadcast to 1000 x the matrix
        q = torch.ones(1, 4, dtype=torch.int8)
        p["packed"]["int8"]["x"] = {"q": q, "scale": torch.ones(1000, 1, dtype=torch.float16)}

    def last(p: dict[str, Any]) -> str:
        return list(p["packed"]["tensors"])[-1]

    edits: list[tuple[str, Callable[[dict[str, Any]], Any], tuple[str, ...]]] = [
        ("format int", lambda p: p.update(format=1), ("is not a mace",)),
        ("config int", lambda p: p.update(config=1), ("config", "dict")),
        ("config tensor", lambda p: p["config"].update(x=torch.zeros(1)), ("config['x']",)),
        ("config unknown", lambda p: p["config"].update(evil=1), ("config", "'evil'")),
        ("config wrong type", lambda p: p["config"].update({big: "many"}), ("config",)),
        ("config huge", lambda p: p["config"].update({big: 10**6}), ("config", "numbers")),
        ("config size", lambda p: p["config"].update({big: 10**9}), (f"config['{big}']",)),
        ("config layers", lambda p: p["config"].update({big: [10**9]}), ("config",)),
        ("config absurd", lambda p: p["config"].update({big: 10**30}), ("config",)),
        ("packed int", lambda p: p.update(packed=5), ("packed",)),
        ("tensors list", lambda p: p["packed"].update(tensors=[1]), ("packed.tensors",)),
        ("tensor shape", lambda p: p["packed"]["tensors"].update({last(p): torch.zeros(3, 3, 3)}),
         ("expected",)),
        ("tensor dtype", lambda p: p["packed"]["tensors"].update(
            {last(p): torch.zeros(1, dtype=torch.complex64)}), ("expected",)),
        ("int8 broadcast", int8, ("packed.int8['x'].scale",)),
        ("extra tensor", lambda p: p["packed"]["tensors"].update(evil=torch.zeros(1)),
         ("does not match", "evil")),
        ("metadata list", lambda p: p.update(metadata=[1]), ("metadata",)),
    ]  # fmt: skip
    return edits


@pytest.mark.parametrize("model", sorted(MODELS))
def test_weights_entries_of_the_wrong_type(model: str, tmp_path: Path) -> None:
    cls, make = MODELS[model]
    good = _payload(make, tmp_path)
    assert cls.load(tmp_path / "good.pt") is not None
    for i, (_, edit, names) in enumerate(_edits(model)):
        payload = torch.load(tmp_path / "good.pt", weights_only=True)
        edit(payload)
        path = tmp_path / f"e{i}.pt"
        torch.save(payload, path)
        refused(lambda p=path: cls.load(p), path.name, *names)
    assert good["format"].startswith("mace-")


def test_shipped_prior_loaders_refuse_hostile_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import mace.priors as priors

    marker = tmp_path / "ran"
    (tmp_path / "boxes.pt").write_bytes(pickle.dumps(Evil(marker)))
    ik = _payload(_ik, tmp_path)
    ik["config"]["cond_center"] = "here"
    torch.save(ik, tmp_path / "panda-ik.pt")
    cvae = _payload(_cvae, tmp_path)
    cvae["config"]["no_such_argument"] = 1
    torch.save(cvae, tmp_path / "airplanes-cvae.pt")
    monkeypatch.setattr(priors, "WEIGHTS_DIR", tmp_path)
    priors.read_file.cache_clear()
    try:
        refused(lambda: priors.load_vae("boxes.pt"), "boxes.pt", "not a readable torch file")
        refused(lambda: priors.load_ik("panda-ik.pt"), "panda-ik.pt", "cond_center")
        refused(lambda: mace.baselines.load("airplanes-cvae"), "airplanes-cvae.pt",
                "config", "no_such_argument")  # fmt: skip
        cvae["config"].pop("no_such_argument")
        cvae["config"]["latent_dim"] = 5  # weights of another shape
        torch.save(cvae, tmp_path / "airplanes-cvae.pt")
        priors.read_file.cache_clear()
        refused(lambda: mace.baselines.load("airplanes-cvae"), "airplanes-cvae.pt")
        for name in ("../boxes.pt", "/etc/passwd", ""):
            with pytest.raises(InputError, match="^filename: "):
                priors.load_ik(name)
    finally:
        priors.read_file.cache_clear()
    assert not marker.exists()


# --------------------------------------------------------------------------------------------
# Training checkpoints (mace train boxes / panda-ik --resume)
# --------------------------------------------------------------------------------------------


def _run(path: Path) -> _trainloop.RunState:
    torch.manual_seed(0)
    model = torch.nn.Linear(2, 2)
    opt = torch.optim.Adam(model.parameters())
    return _trainloop.RunState(path, model, opt, torch.Generator(), {"lr": 1e-3})


def test_hostile_training_checkpoints(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    run = _run(path)
    run.history = [{"iteration": 1, "loss": 1.0, "time": 0.1}]
    run.checkpoint(1)
    good = _saves.load_checked(path)
    _run(path).resume(["lr"], {}, lambda _: None)
    marker = tmp_path / "ran"
    edits: list[tuple[str, Any, tuple[str, ...]]] = [
        ("model", 3, ("model", "dict")),
        ("model", {"weight": torch.zeros(5, 5), "bias": torch.zeros(2)}, ("model['weight']",)),
        ("model", {"weight": torch.zeros(2, 2)}, ("model", "missing")),
        ("generator", [1, 2], ("generator",)),
        ("history", "loss", ("history",)),
        ("history", [{"loss": torch.zeros(1)}], ("history",)),
        ("iteration", -1, ("iteration",)),
        ("iteration", 2.5, ("iteration",)),
        ("elapsed_s", float("nan"), ("elapsed_s",)),
        ("config", {"lr": torch.zeros(1)}, ("config",)),
        ("config", 5, ("config",)),
        ("optimizer", "adam", ("optimizer",)),
        ("optimizer", {"state": {}, "param_groups": 3}, ("not a checkpoint of this run",)),
        ("iteration", "<drop>", ("iteration", "missing")),
    ]
    for i, (key, value, names) in enumerate(edits):
        state = {k: v for k, v in good.items()}
        state.pop(key) if value == "<drop>" else state.__setitem__(key, value)
        case = tmp_path / f"c{i}.pt"
        _trainloop.save_atomically(case, state)
        run = _run(case)
        before = [p.detach().clone() for p in run.model.parameters()]
        refused(lambda r=run: r.resume(["lr"], {}, lambda _: None), case.name, *names)
        if key != "optimizer":  # checked before anything is restored
            assert all(
                torch.equal(a, b) for a, b in zip(before, run.model.parameters(), strict=True)
            )
    for name, data in (("pickled.pt", pickle.dumps(Evil(marker))),
                       ("truncated.pt", path.read_bytes()[:200])):  # fmt: skip
        (tmp_path / name).write_bytes(data)
        refused(lambda n=name: _run(tmp_path / n).resume(["lr"], {}, print), name, "torch file")
    os.mkfifo(tmp_path / "fifo.pt")
    refused(lambda: _run(tmp_path / "fifo.pt").resume(["lr"], {}, print), "fifo.pt", "FIFO")
    assert not marker.exists()
    assert _weights.BUILD_SLACK > 0


_SAVER = """
import sys, torch, mace
from mace.models import Gaussian

class Near:
    def score(self, x):
        return torch.exp(-((x - 1.0) ** 2).sum(1))

r = mace.tune(Gaussian(2), Near(), steps=2, samples=8, resample_every=1, quantile=0.5,
              lr=1e-2, seed=int(sys.argv[2]), progress=False)
for _ in range(int(sys.argv[3])):
    r.save(sys.argv[1])
print("saved")
"""


def test_processes_saving_one_path_at_once_never_fail_and_leave_one_save(tmp_path: Path) -> None:
    import subprocess

    target = tmp_path / "run"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _SAVER, str(target), str(seed), "60"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for seed in (0, 1)
    ]
    outs = [p.communicate(timeout=240)[0] for p in procs]
    for p, out in zip(procs, outs, strict=True):
        assert p.returncode == 0 and "saved" in out, out[-2000:]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run"]  # no .tmp-/.old- leftovers
    loaded = mace.TuneResult.load(target, mace.models.Gaussian(2))
    assert len(loaded.history) == 2
