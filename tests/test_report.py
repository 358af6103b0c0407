"""The library's report helpers (tables, timing lines) and shared metrics (diversity)."""

from __future__ import annotations

import numpy as np
import torch

from mace import metrics, plots, report
from mace.scoring import chamfer_k


def test_diversity_is_the_mean_pairwise_chamfer():
    rng = np.random.default_rng(0)
    c = torch.from_numpy(rng.standard_normal((5, 64, 3)).astype(np.float32))
    want = np.mean(
        [float(chamfer_k(c[i], c[j], k=1)[0]) for i in range(5) for j in range(5) if i != j]
    )
    assert abs(metrics.diversity(c) - want) <= 1e-4 * want
    assert metrics.diversity(c[:1]) == 0.0
    d = metrics.chamfer_to_truth(c, c[0])
    assert d.shape == (5,) and float(d[0]) == 0.0


def test_format_table_mixes_numbers_and_mean_std():
    text = report.format_table(
        {"prior": {"score": (0.5, 0.1), "time s": 1.25}, "MACE": {"score": 0.9}}, "title"
    )
    lines = text.splitlines()
    assert lines[0] == "title" and "prior" in lines[1] and "MACE" in lines[1]
    assert "0.5 ± 0.1" in text and "1.25" in text and "—" in lines[3]  # MACE has no time


def test_format_timing():
    line = report.format_timing("MACE time", {"sample": 1.234, "total": 2.0})
    assert line == "MACE time: sample 1.23 s, total 2.00 s"


def test_plot_clouds_returns_fig_and_axes(tmp_path):
    rng = np.random.default_rng(1)
    fig, axes = plots.plot_clouds(rng.random((3, 100, 3)), observation=rng.random((20, 3)), n=3)
    assert len(axes) == 3 and axes[0].figure is fig
    fig2, axes2 = plots.plot_clouds(rng.random((3, 100, 3)), axes=axes)
    assert fig2 is fig
    path = plots.save(fig, tmp_path / "sub" / "clouds.png")
    assert (tmp_path / "sub" / "clouds.png").stat().st_size > 1000 and path.endswith(".png")
