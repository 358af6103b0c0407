"""The completion demo end to end (short schedule), its figures and its metrics."""

from __future__ import annotations

import numpy as np
import torch

from mace import cli, demos, plots
from mace.scoring import chamfer_k


def test_diversity_is_the_mean_pairwise_chamfer():
    rng = np.random.default_rng(0)
    c = torch.from_numpy(rng.standard_normal((5, 64, 3)).astype(np.float32))
    want = np.mean(
        [float(chamfer_k(c[i], c[j], k=1)[0]) for i in range(5) for j in range(5) if i != j]
    )
    assert abs(demos.diversity(c) - want) <= 1e-4 * want


def test_plot_clouds_returns_fig_and_axes(tmp_path):
    rng = np.random.default_rng(1)
    fig, axes = plots.plot_clouds(rng.random((3, 100, 3)), observation=rng.random((20, 3)), n=3)
    assert len(axes) == 3 and axes[0].figure is fig
    fig2, axes2 = plots.plot_clouds(rng.random((3, 100, 3)), axes=axes)
    assert fig2 is fig
    path = plots.save(fig, tmp_path / "sub" / "clouds.png")
    assert (tmp_path / "sub" / "clouds.png").stat().st_size > 1000 and path.endswith(".png")


def test_completion_demo_cli_runs_and_writes_figures(tmp_path, capsys):
    rc = cli.main(["demo", "completion", "--steps", "256", "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "mean score" in out and "posterior" in out and "total s" in out
    for name in ("prior.png", "posterior.png", "scores.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_completion_demo_raises_the_mean_score(tmp_path):
    r = demos.completion(seed=1, out=tmp_path, steps=512, progress=False)
    # measured: 0.104 -> 0.222 (seed 1, 512 of the 4000 steps)
    assert r["table"]["posterior"]["mean score"] > 1.3 * r["table"]["prior"]["mean score"]
