"""``mace view``: the files ``mace demo|infer`` write for it, their reader (hostile files
refused, named), the command line's errors; and the browser tests (``tests/on_view``), run
by pytest inside a private network namespace as the Ray tests are.

The browser tests need the extra (``pip install "mace[view]"``: viser, Playwright) and
Debian's Chromium (``apt-get install chromium``); they are skipped, with the reason, where
one is missing or no network namespace can be made. By hand::

    unshare -n sh -c 'ip link set lo up && MACE_VIEW_NETNS=1 python -m pytest tests/on_view'
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import _netns
import _view_folders
import numpy as np
import pytest

from mace import cli
from mace.errors import FormatError
from mace.view import _data, load

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def completion(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import torch

    torch.set_num_threads(1)
    return _view_folders.build("completion", tmp_path_factory.mktemp("view") / "completion")


def test_the_folder_holds_what_the_viewer_shows(completion):
    meta = json.loads((completion / "view.json").read_text())
    assert meta["domain"] == "completion" and meta["methods"] == ["prior", "mace", "subset"]
    assert meta["table"]["MACE"]["mean score"] is not None and "tuning" in meta["timing"]
    data = load(completion)
    a = data.arrays
    assert a["samples.mace"].shape == (64, 2048, 3) and a["scores.mace"].shape == (64,)
    assert a["observation"].ndim == 2 and a["truth"].shape[1] == 3 and a["plane"].shape == (4,)
    assert "population.subset" in a and all(x.dtype == np.float32 for x in a.values())
    assert data.methods == ["prior", "mace", "subset"] and data.label("mace") == "MACE"
    with np.load(completion / "view.npz", allow_pickle=False) as z:  # plain arrays
        assert set(z.files) == set(meta["arrays"])


def _rewrite(folder: Path, out: Path, **arrays: np.ndarray) -> Path:
    shutil.copytree(folder, out)
    with np.load(folder / "view.npz", allow_pickle=False) as z:
        kept = {k: z[k] for k in z.files}
    kept.update(arrays)
    np.savez(out / "view.npz", **kept)
    return out


def test_hostile_view_files_are_refused_and_named(completion, tmp_path):
    bad = _rewrite(completion, tmp_path / "nan", **{"scores.mace": np.full(64, np.nan)})
    with pytest.raises(FormatError, match=r"view\.npz: .*scores\.mace: non-finite"):
        load(bad)
    bad = _rewrite(completion, tmp_path / "shape", **{"samples.mace": np.zeros((64, 5))})
    with pytest.raises(FormatError, match=r"samples\.mace: expected \(n, points, 3\)"):
        load(bad)
    bad = _rewrite(completion, tmp_path / "name", **{"../evil": np.zeros(3)})
    with pytest.raises(FormatError, match="an unexpected entry"):
        load(bad)
    bad = _rewrite(completion, tmp_path / "obj", **{"truth": np.array([None, 1], dtype=object)})
    with pytest.raises(FormatError, match="view.npz"):
        load(bad)  # an object array (a pickle) is never read
    bad = tmp_path / "claims"  # a header that claims far more than the entry holds
    shutil.copytree(completion, bad)
    with zipfile.ZipFile(bad / "view.npz", "w") as z:
        header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (100000000, 3), }"
        header += b" " * (118 - len(header)) + b"\n"
        z.writestr("truth.npy", b"\x93NUMPY\x01\x00v\x00" + header + b"\x00" * 12)
    with pytest.raises(FormatError, match=r"truth: shape \(100000000, 3\) larger"):
        load(bad)
    (bad / "view.json").write_text('{"format": "mace-view", "version": 1, "domain": "x"}')
    with pytest.raises(FormatError, match=r"view\.json: domain: expected one of"):
        load(bad)
    (bad / "view.json").write_text("[" * 100_000)
    with pytest.raises(FormatError, match=r"view\.json: expected"):
        load(bad)
    os.remove(bad / "view.json")
    with pytest.raises(FormatError, match="neither view.json"):
        load(bad)
    with pytest.raises(FormatError, match="no such folder"):
        load(tmp_path / "missing")


def test_a_tune_result_folder_shows_its_best_samples(tmp_path):
    import mace
    from mace import domains

    d = domains.get("grasp", draws=8)
    o = d.observations(1)[0]
    result = mace.tune(d.prior(), d.task(o), schedule=d.schedule.replace(steps=2, samples=16,
                       batch=8, resample_every=1), progress=False)  # fmt: skip
    result.save(tmp_path / "model")
    data = load(tmp_path / "model")
    assert data.domain == "result" and data.methods == ["mace"]
    assert data.arrays["samples.mace"].shape[2] == 3
    assert any("observation is unknown" in n for n in data.notes)


def test_command_line_errors(completion, tmp_path, capsys, monkeypatch):
    assert cli.main(["view", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "viser", None)  # the extra is not installed
    assert cli.main(["view", str(completion)]) == 2
    assert 'pip install "mace[view]"' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["view", str(completion), "--port", "70000"])
    assert "--port" in capsys.readouterr().err
    p = cli.build_parser()
    assert p.parse_args(["demo", "grasp", "--view"]).view
    assert p.parse_args(["infer", "reach", "--observation", "s.yaml", "--view"]).view


def test_without_viser_the_reader_still_works(completion, monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)
    assert load(completion).domain == "completion"
    assert _data.MAX_VIEW_SAMPLES == 64


# --------------------------------------------------------------------------------------------
# the browser tests, in a private network namespace
# --------------------------------------------------------------------------------------------

FILES = sorted(p.name for p in (HERE / "on_view").glob("test_*.py"))


@pytest.fixture(scope="module")
def namespace() -> list[str]:
    for name in ("viser", "playwright"):
        if not _netns.installed(name):
            pytest.skip(f'{name} is not installed: pip install "mace[view]"')
    if not (os.environ.get("MACE_CHROMIUM") or shutil.which("chromium")):
        pytest.skip("Chromium is not installed: apt-get install chromium")
    prefix = _netns.namespace_command()
    if prefix is None:
        pytest.skip("cannot make a private network namespace here (unshare -n / ip)")
    return prefix


@pytest.mark.parametrize("name", FILES)
def test_view_in_a_browser_in_a_private_network_namespace(namespace, name):
    env = dict(os.environ, MACE_VIEW_NETNS="1")
    inner = (
        f"ip link set lo up && exec {sys.executable} -m pytest -q -p no:cacheprovider "
        f"-o addopts='' {HERE / 'on_view' / name}"
    )
    run = subprocess.run(
        [*namespace, "sh", "-c", inner], env=env, capture_output=True, text=True, timeout=900
    )
    assert run.returncode == 0, f"{name}: pytest exit {run.returncode}\n{run.stdout[-6000:]}"
    assert " passed" in run.stdout and "skipped" not in run.stdout, run.stdout[-3000:]
