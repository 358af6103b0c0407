"""mace.domains: one shape for the three experiments, the shared evaluate/demo/infer path,
the CLI over it, and the layering rule (the library never imports a domain, no domain
imports another)."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import mace
from mace import cli, domains
from mace.models import LatentPriorVAE, PointCloudVAE

PACKAGE = Path(mace.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def test_layers_library_never_imports_a_domain_and_domains_not_each_other():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        imports = _imports(path)
        if rel.parts[0] != "domains":
            if rel.parts in (("cli.py",), ("__init__.py",)):  # the CLI and the package root
                continue  # sit above both layers
            bad = {i for i in imports if i.startswith("mace.domains")}
            assert not bad, f"library module {rel} imports {bad}"
        elif len(rel.parts) > 2:  # mace/domains/<name>/...
            own = rel.parts[1]
            for other in domains.names():
                if other != own:
                    bad = {i for i in imports if i.startswith(f"mace.domains.{other}")}
                    assert not bad, f"{rel} imports the {other} domain: {bad}"


def test_names_get_and_the_paper_schedules():
    assert domains.names()[:3] == ("completion", "grasp", "reach")
    c, g, r = (domains.get(n) for n in ("completion", "grasp", "reach"))
    assert c.schedule == mace.Schedule(4000, 256, 128, 1 / 32, 1e-3, batch=128, level=0.47)
    kw = g.schedule.kwargs()
    assert kw.pop("level") == g.schedule.level is not None
    assert kw == dict(
        steps=2500, samples=256, resample_every=32, batch=128, quantile=1 / 16, lr=2e-4
    )
    assert r.schedule.level == pytest.approx(np.exp(-0.01))  # free and within 1 cm
    box = r.observations(3)[2]
    assert box.scene.name == "box" and r.schedule_for(box).samples == 4096
    assert r.schedule_for(box).elites == 16 and r.schedule.elites == 2
    assert c.schedule.describe() == "T=4000, N=256, K=128, B=128, Adam 0.001, q=1/32, level 0.47"
    assert c.schedule.simulations == 256 * 32
    with pytest.raises(mace.InputError, match=r"^domain: expected one of"):
        domains.get("juggling")
    with pytest.raises(mace.InputError, match=r"^quantile: expected"):
        mace.Schedule(10, 8, 2, 0.0, 1e-3)
    with pytest.raises(mace.InputError, match=r"^batch: expected"):
        mace.Schedule(10, 8, 2, 0.5, 1e-3, batch=9)
    assert domains.get("reach", scenes=("box",)).scenes == ("box",)


def test_observations_are_reproducible_and_tasks_score_in_unit_interval():
    for name in ("completion", "grasp"):
        d = domains.get(name)
        a, b = d.observations(2, seed=3), d.observations(2, seed=3)
        assert [o.name for o in a] == [o.name for o in b] and len(a) == 2
        np.testing.assert_array_equal(a[1].truth, b[1].truth)
        assert d.observations(1, seed=3)[0].name == a[0].name  # the first of the same seed's
        s = d.task(a[0]).score(torch.from_numpy(np.stack([a[0].truth] * 2)))
        assert s.shape == (2,) and bool(((s >= 0) & (s <= 1)).all())
    with pytest.raises(mace.InputError, match=r"^n: expected"):
        domains.get("completion").observations(0)
    with pytest.raises(mace.InputError, match=r"^n: expected at most 1"):
        domains.get("reach", scenes=("wall",)).observations(2)


def test_tune_accepts_a_schedule_and_keywords_override_it():
    d = domains.get("completion")
    o = d.observations(1)[0]
    small = small_vae()
    r = mace.tune(small, d.task(o), schedule=d.schedule.replace(steps=8), progress=False)
    assert len(r.history) == 8 and r.config["samples"] == 256 and r.config["batch"] == 128
    r2 = mace.tune(small, d.task(o), schedule=d.schedule, steps=4, samples=16, progress=False)
    assert len(r2.history) == 4 and r2.config["samples"] == 16 and r2.config["batch"] == 8
    with pytest.raises(mace.InputError, match=r"^schedule: expected"):
        mace.tune(small, d.task(o), schedule={"steps": 3}, progress=False)


def small_vae(points: int = 256) -> LatentPriorVAE:
    torch.manual_seed(0)
    vae = PointCloudVAE(
        latent_dim=8, num_points=points, encoder_channels=(16, 32), encoder_hidden=32,
        decoder_channels=(32, 64), sigma_z=0.2,
    )  # fmt: skip
    return LatentPriorVAE(vae.requires_grad_(False).eval())


def test_completion_metrics_and_run_on_a_small_prior():
    d = domains.get("completion", draws=32)
    o = d.observations(1)[0]
    prior = small_vae()
    before = prior.mu.detach().clone()
    runs = d.run(o, ("prior", "mace", "best"), steps=16, prior=prior)
    torch.testing.assert_close(prior.mu.detach(), before)  # the given prior is not tuned
    assert list(runs) == ["prior", "mace", "best"] and runs["mace"].result is not None
    m = d.metrics(runs["mace"].output, o)
    assert set(m) == {"mean score", "CD to truth (mean)", "CD to truth (best)", "diversity"}
    assert m["CD to truth (mean)"] >= m["CD to truth (best)"] >= 0
    row = d.run_metrics(runs["mace"], o, 0)
    assert row["time s"] > 0
    with pytest.raises(mace.InputError, match=r"^methods: expected one of"):
        d.run(o, ("prior", "cvae"), prior=prior)


def test_completion_demo_cli_writes_the_figures_and_raises_the_score(tmp_path, capsys):
    rc = cli.main(
        ["demo", "completion", "--steps", "512", "--seed", "1", "--out", str(tmp_path),
         "--no-progress"]
    )  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "mean score" in out and "MACE" in out and "MACE time" in out and "total" in out
    for name in ("truth.png", "prior.png", "posterior.png", "scores.png"):
        assert (tmp_path / name).stat().st_size > 1000
    r = domains.demo("completion", seed=1, out=tmp_path / "again", steps=512, progress=False)
    # measured: 0.104 -> 0.222 (seed 1, 512 of the 4000 steps)
    assert r["table"]["MACE"]["mean score"] > 1.3 * r["table"]["prior"]["mean score"]


def test_grasp_eval_on_one_object_through_the_cli(tmp_path, capsys):
    path = tmp_path / "e.json"
    rc = cli.main(
        ["eval", "grasp", "-n", "1", "--layouts", "default", "--steps", "32",
         "--samples", "8", "--json", str(path), "--no-progress"]
    )  # fmt: skip
    assert rc == 0 and "default fingers: 1 observation(s)" in capsys.readouterr().out
    summary = json.loads(path.read_text())["summary"]["default fingers"]
    assert set(summary) == {"prior", "MACE", "subset", "CVAE"}
    assert {"population", "simulations", "level reached"} <= set(summary["subset"])
    assert set(summary["CVAE"]) >= {"mean score", "CD to truth (mean)", "time s"}


def test_grasp_demo_cli_writes_the_figures(tmp_path, capsys):
    rc = cli.main(
        ["demo", "grasp", "--ood", "--steps", "64", "--methods", "mace,cvae", "--out",
         str(tmp_path), "--no-progress"]
    )  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "ood fingers" in out and "CVAE" in out and "MACE time" in out
    for name in ("truth", "prior", "posterior", "cvae", "scores"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    assert not (tmp_path / "posterior-subset.png").exists()  # only the methods asked for


def test_reach_evaluate_runs_the_protocol_on_a_tiny_budget(capsys):
    d = domains.get("reach", scenes=("window",), batches=2, batch_size=256, restarts=2,
                    refine_starts=2)  # fmt: skip
    ev = d.evaluate(steps=8, progress=False, keep_runs=True)
    table = ev.summary["window"]
    assert set(table) == {"prior", "MACE", "subset", "numerical", "MACE+refine"}
    assert table["subset"]["population"][0] > 0 and table["subset"]["pop. clusters"][0] >= 1
    for col in table.values():
        assert 0.0 <= col["answers (frac)"][0] <= 1.0
        assert col["time s"][0] > 0
    assert 0.0 <= table["MACE"]["free frac (samples)"][0] <= 1.0
    runs = ev.runs["scene window"][0]
    assert runs["mace"].samples.shape == (2, 256, 7) and len(runs["mace"].result.history) == 8
    best = d.best_configurations(runs["mace"].samples, d.observations(1)[0])
    assert best.shape == (2, 7)
    assert "MACE+refine" in capsys.readouterr().out
    with pytest.raises(mace.InputError, match=r"^batches: expected"):
        domains.get("reach", batches=0)


def test_reach_demo_cli_writes_figures(tmp_path):
    argv = ["demo", "reach", "--scene", "box", "--steps", "4", "--batches", "1", "--batch-size",
            "256", "--restarts", "1", "--no-progress"]  # fmt: skip
    assert cli.main([*argv, "--out", str(tmp_path / "default")]) == 0
    names = sorted(p.name for p in (tmp_path / "default").iterdir())
    assert names == [  # the demo runs MACE (and shows the prior) unless told otherwise
        ".mace-output",
        "box_posterior.png",
        "box_posterior_render.png",
        "box_prior.png",
        "box_prior_render.png",
        "box_scores.png",
        "view-scene.json",  # what mace view shows
        "view.json",
        "view.npz",
    ]
    assert cli.main([*argv, "--methods", "mace,subset", "--out", str(tmp_path / "more")]) == 0
    names = sorted(p.name for p in (tmp_path / "more").iterdir())
    assert names == [
        ".mace-output",
        "box_population-subset.png",
        "box_posterior-subset.png",
        "box_posterior-subset_render.png",
        "box_posterior.png",
        "box_posterior_render.png",
        "box_prior.png",
        "box_prior_render.png",
        "box_scores-subset.png",
        "box_scores.png",
        "view-scene.json",
        "view.json",
        "view.npz",
    ]


def test_cli_parses_every_command():
    p = cli.build_parser()
    a = p.parse_args(["eval", "grasp", "-n", "3", "--layouts", "ood"])
    assert a.n == 3 and a.layouts == ["ood"] and a.func is not None
    a = p.parse_args(["demo", "grasp", "--ood", "--steps", "10"])
    assert a.ood and a.steps == 10
    a = p.parse_args(["train", "airplanes-cvae", "--iterations", "5"])
    assert a.prior == "airplanes-cvae" and a.iterations == 5
    a = p.parse_args(["infer", "completion", "--observation", "x.ply", "--plane", "0", "0",
                      "1", "0.1"])  # fmt: skip
    assert a.plane == [0.0, 0.0, 1.0, 0.1]
    a = p.parse_args(["eval", "reach", "--scene", "box", "--methods", "prior", "mace"])
    assert a.scene == "box" and a.methods == ["prior", "mace"]


def test_infer_completion_on_a_ply_scan(tmp_path, capsys):
    d = domains.get("completion")
    o = d.observations(1, seed=2)[0]
    scan = tmp_path / "scan.ply"
    mace.data.write_cloud(scan, o.partial)
    out = tmp_path / "out"
    rc = cli.main(["infer", "completion", "--observation", str(scan), "--steps", "64",
                   "--out", str(out), "--no-progress"])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "scan.ply" in text and "saved:" in text
    assert (out / "model" / "result.json").exists() and (out / "samples.npy").exists()
    assert np.load(out / "samples.npy").shape == (256, 2048, 3)
    assert (out / "sample-000.ply").exists() and (out / "posterior.png").stat().st_size > 1000
    loaded = mace.TuneResult.load(out / "model", mace.priors.load("boxes"))
    assert len(loaded.history) == 64


def test_infer_grasp_on_a_contacts_file(tmp_path, capsys):
    d = domains.get("grasp")
    o = d.observations(1, seed=1)[0]
    task = d.task(o)
    path = tmp_path / "grasp.json"
    path.write_text(
        json.dumps(
            {
                "fingers": "default",
                "radius": 0.04,
                "contacts": [None if np.isnan(c[0]) else c.tolist() for c in task.contacts],
            }
        )
    )
    loaded = d.load_observation(path)
    x = torch.from_numpy(np.stack([o.truth] * 2))
    torch.testing.assert_close(d.task(loaded).score(x), task.score(x))
    rc = cli.main(["infer", "grasp", "--observation", str(path), "--steps", "16",
                   "--out", str(tmp_path / "out"), "--no-progress"])  # fmt: skip
    assert rc == 0 and (tmp_path / "out" / "posterior.png").exists()


def test_infer_reach_on_a_yaml_scene_and_bad_files(tmp_path, capsys):
    path = tmp_path / "scene.yaml"
    path.write_text(
        "name: shelf\ntarget: [0.1, 0.2, 0.4]\nbase_position: [-0.6, 0.0, 0.0]\n"
        "boxes:\n  - center: [0.1, 0.2, 0.2]\n    size: [0.2, 0.2, 0.02]\n"
    )
    out = tmp_path / "out"
    rc = cli.main(["infer", "reach", "--observation", str(path), "--steps", "8", "--batches",
                   "1", "--batch-size", "128", "--out", str(out), "--no-progress"])  # fmt: skip
    assert rc == 0
    assert (out / "samples.npy").exists() and (out / "best.json").exists()
    assert (out / "posterior.png").exists()  # a scene's name never names a file
    bad = tmp_path / "bad.yaml"
    bad.write_text("target: [0.1, 0.2]\n")
    assert cli.main(["infer", "reach", "--observation", str(bad), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "target" in err and "Traceback" not in err
    assert cli.main(["infer", "completion", "--observation", str(tmp_path / "none.ply")]) == 2
    assert "none.ply" in capsys.readouterr().err
