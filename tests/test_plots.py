"""mace.plots: every figure returns (fig, axes), has a title, saves, and point clouds fill
their panels."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mace import plots
from mace.models.vae import LatentSamples


def _box(rng: np.random.Generator, size: tuple[float, float, float], n: int = 600) -> np.ndarray:
    """``n`` points on the surface of a box of ``size`` centred at the origin."""
    p = rng.uniform(-0.5, 0.5, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = rng.choice([-0.5, 0.5], n)
    return p * np.asarray(size)


def _plane(rng: np.random.Generator, n: int = 600) -> np.ndarray:
    """A flat "airplane": wide in x and y, thin in z."""
    p = rng.uniform(-1.0, 1.0, (n, 3)) * [1.0, 0.9, 0.05]
    return p


def _saved(fig, tmp_path, name="f.png") -> int:
    path = plots.save(fig, tmp_path / name)
    return (tmp_path / name).stat().st_size if path.endswith(".png") else 0


def _longest_axis_cover(ax, cloud: np.ndarray) -> float:
    """The fraction of the panel's range along the cloud's longest axis that it covers."""
    ext = np.ptp(cloud, axis=0)
    i = int(np.argmax(ext))
    lim = (ax.get_xlim, ax.get_ylim, ax.get_zlim)[i]()
    return float(ext[i] / (lim[1] - lim[0]))


def _ink_fraction(path) -> tuple[float, float]:
    """Width and height of the non-white part of a saved PNG, as fractions of the image."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    ink = np.argwhere(img.min(axis=2) < 0.9)
    (y0, x0), (y1, x1) = ink.min(0), ink.max(0)
    return (x1 - x0) / img.shape[1], (y1 - y0) / img.shape[0]


def test_plot_clouds_limits_are_tight_per_panel(tmp_path):
    rng = np.random.default_rng(0)
    # very different sizes and places: with one shared box the small ones would be specks
    clouds = np.stack(
        [
            _box(rng, (1.0, 1.0, 1.0)),
            _box(rng, (0.1, 0.2, 0.3)) + 5.0,
            _box(rng, (2.0, 0.5, 0.5)) - 3.0,
        ]
    )
    fig, axes = plots.plot_clouds(clouds, n=3, suptitle="three boxes")
    assert len(axes) == 3 and all(ax.figure is fig for ax in axes)
    for ax, c in zip(axes, clouds, strict=True):
        assert _longest_axis_cover(ax, c) >= 0.7
    assert fig._suptitle.get_text() == "three boxes"
    assert _saved(fig, tmp_path) > 1000


def test_plot_clouds_overlay_is_inside_the_limits():
    rng = np.random.default_rng(1)
    cloud = _box(rng, (1.0, 1.0, 1.0))
    obs = cloud[:50] + [0.8, 0.0, 0.0]  # sticks out of the cloud
    fig, axes = plots.plot_clouds(cloud, observation=obs)
    ax = axes[0]
    for i, lim in enumerate((ax.get_xlim(), ax.get_ylim(), ax.get_zlim())):
        assert lim[0] <= min(cloud[:, i].min(), obs[:, i].min())
        assert lim[1] >= max(cloud[:, i].max(), obs[:, i].max())
    assert len(ax.collections) == 2  # the cloud, the observation
    assert fig.legends, "an overlay gets a legend"


def test_plot_clouds_fill_the_saved_figure(tmp_path):
    rng = np.random.default_rng(2)
    for name, cloud in (("box", _box(rng, (1.0, 0.7, 0.5))), ("plane", _plane(rng))):
        fig, _ = plots.plot_clouds(cloud, suptitle=name)
        path = plots.save(fig, tmp_path / f"{name}.png")
        w, h = _ink_fraction(path)
        assert w >= 0.8, (name, w, h)  # before: about 0.45


def test_plot_clouds_equal_aspect_and_flat_clouds_seen_from_higher():
    rng = np.random.default_rng(3)
    fig, axes = plots.plot_clouds(_plane(rng)[None])
    ax = axes[0]
    ranges = np.array([np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())])
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect.max(), ranges / ranges.max(), rtol=1e-6)
    assert ax.elev == pytest.approx(40.0)
    _, axes = plots.plot_clouds(_box(rng, (1.0, 1.0, 1.0)))
    assert axes[0].elev == pytest.approx(25.0)
    _, axes = plots.plot_clouds(_plane(rng), elev=10.0, azim=30.0)
    assert (axes[0].elev, axes[0].azim) == (10.0, 30.0)


def test_plot_clouds_shared_limits():
    rng = np.random.default_rng(4)
    clouds = np.stack([_box(rng, (1.0, 1.0, 1.0)), _box(rng, (0.2, 0.2, 0.2)) + 2.0])
    _, axes = plots.plot_clouds(clouds, shared_limits=True, title="shared")
    assert axes[0].get_xlim() == axes[1].get_xlim()
    assert axes[0].get_zlim() == axes[1].get_zlim()
    assert axes[0].figure._suptitle.get_text() == "shared"


def test_plot_clouds_into_given_axes_and_default_title(tmp_path):
    plt = plots._pyplot()
    fig = plt.figure(figsize=(6, 3))
    given = [fig.add_subplot(1, 2, i + 1, projection="3d") for i in range(2)]
    rng = np.random.default_rng(5)
    fig2, axes = plots.plot_clouds(
        rng.random((2, 100, 3)), axes=np.array(given), titles=["a", "b"], point_size=3.0
    )
    assert fig2 is fig and axes[:2] == given
    assert [ax.get_title() for ax in axes] == ["a", "b"]
    assert fig._suptitle is None  # the caller's figure: its title is left alone
    _, own = plots.plot_clouds(rng.random((2, 100, 3)))
    assert own[0].figure._suptitle.get_text() == "2 clouds of 100 points"
    assert _saved(fig, tmp_path) > 1000
    with pytest.raises(ValueError):
        plots.plot_clouds(rng.random((3, 10, 3)), axes=given)


def test_plot_clouds_marker_size_scales_with_points():
    rng = np.random.default_rng(6)
    _, small = plots.plot_clouds(rng.random((2, 100, 3)))
    _, large = plots.plot_clouds(rng.random((2, 2048, 3)))
    s_small = small[0].collections[0].get_sizes()[0]
    s_large = large[0].collections[0].get_sizes()[0]
    assert s_small > s_large >= 1.0


def test_plot_clouds_panel_titles_and_fingers(tmp_path):
    rng = np.random.default_rng(7)
    cloud = _plane(rng, 256)
    contacts = cloud[:3].copy()
    fingers = (contacts, np.tile([0.0, 0.0, -1.0], (3, 1)), 0.03)
    fig, axes = plots.plot_clouds(
        np.stack([cloud, cloud]), fingers=fingers, titles=["one", "two"], suptitle="fingers"
    )
    assert [ax.get_title() for ax in axes] == ["one", "two"]
    assert len(axes[0].collections) == 1 + 3
    ends = plots._finger_ends(*fingers).reshape(-1, 3)
    for i, lim in enumerate((axes[0].get_xlim(), axes[0].get_ylim(), axes[0].get_zlim())):
        assert lim[0] <= ends[:, i].min() and lim[1] >= ends[:, i].max()
    assert _saved(fig, tmp_path) > 1000


def test_plot_truth(tmp_path):
    rng = np.random.default_rng(8)
    truth = _box(rng, (1.0, 0.5, 0.8))
    fig, axes = plots.plot_truth(truth, observation=truth[truth[:, 2] > 0.3])
    assert len(axes) == 1 and fig._suptitle.get_text() == "ground truth"
    assert fig.get_figwidth() * fig.get_figheight() > 15  # one larger panel
    assert _longest_axis_cover(axes[0], truth) >= 0.7
    assert _saved(fig, tmp_path) > 1000


def test_latent_samples_as_array():
    points = torch.randn(3, 5, 3)
    draw = LatentSamples(points, torch.randn(3, 2))
    a = np.asarray(draw)
    assert a.shape == (3, 5, 3)
    np.testing.assert_array_equal(a, points.numpy())
    assert np.asarray(draw, dtype=np.float64).dtype == np.float64
    b = np.array(draw, copy=True)
    b[0] = 0
    assert float(points[0].abs().sum()) > 0  # a copy
    fig, axes = plots.plot_clouds(draw, n=2)
    assert len(axes) == 2


def _history(steps: int = 30, loss: bool = True) -> dict[str, np.ndarray]:
    s = np.arange(steps)
    mean = 1 - np.exp(-s / 10)
    return {
        "step": s,
        "mean": mean * 0.5,
        "max": mean,
        "threshold": mean * 0.7,
        "loss": np.exp(-s / 10) if loss else np.full(steps, np.nan),
    }


def test_plot_scores(tmp_path):
    fig, axes = plots.plot_scores(_history(), title="a tuning")
    assert len(axes) == 2 and axes[0].figure is fig
    assert fig._suptitle.get_text() == "a tuning"
    assert len(axes[0].lines) == 3 and len(axes[1].lines) == 1
    assert _saved(fig, tmp_path) > 1000
    # a TuneResult-like object: .history and .method; no loss ("best"): one panel
    fig, axes = plots.plot_scores(SimpleNamespace(history=_history(loss=False), method="best"))
    assert len(axes) == 1 and "best" in fig._suptitle.get_text()
    plt = plots._pyplot()
    fig0, ax0 = plt.subplots()
    fig, axes = plots.plot_scores(_history(), axes=ax0)
    assert fig is fig0 and axes == [ax0]
    with pytest.raises(ValueError):
        plots.plot_scores(_history(), axes=[ax0, ax0, ax0])


def test_plot_scores_of_a_history(tmp_path):
    from mace.tuning import History

    h = _history(12)
    hist = History(
        **h,
        elapsed=np.linspace(0, 1, 12),
        n_bad=np.zeros(12, dtype=np.int64),
        resampled=np.ones(12, dtype=bool),
    )
    fig, axes = plots.plot_scores(hist)
    assert len(axes) == 2 and "12 steps" in fig._suptitle.get_text()
    assert _saved(fig, tmp_path) > 1000


@pytest.fixture(scope="module")
def wall():
    from mace.scoring import ArmChecker
    from mace.tasks import scenes

    scene = scenes.wall()
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(scene.robot.lower), np.asarray(scene.robot.upper)
    q = lo + (hi - lo) * rng.random((2, scene.robot.dof))
    return scene, ArmChecker(scene.robot, scene.obstacles), q


def test_plot_arms(tmp_path, wall):
    scene, checker, q = wall
    fig, axes = plots.plot_arms(checker, torch.as_tensor(q), scene.target, title="wall")
    assert len(axes) == 2 and axes[0].figure is fig
    assert fig._suptitle.get_text() == "wall"
    # the box holds the arms, the wall and the target
    for ax in axes:
        lims = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
        t = np.asarray(scene.target)
        assert np.all(lims[:, 0] <= t) and np.all(t <= lims[:, 1])
    assert _saved(fig, tmp_path) > 1000
    fig, axes = plots.plot_arms(checker, q[:1])
    assert len(axes) == 1 and "1 configuration" in fig._suptitle.get_text()


def test_render_arms(tmp_path, wall):
    pytest.importorskip("pybullet")
    scene, _, q = wall
    fig, axes = plots.render_arms(
        scene.robot, scene.obstacles, q, scene.target, title="render", size=(160, 120)
    )
    assert len(axes) == 2 and fig._suptitle.get_text() == "render"
    assert axes[0].images[0].get_array().shape == (120, 160, 3)
    assert _saved(fig, tmp_path) > 1000
