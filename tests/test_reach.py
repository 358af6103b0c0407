"""The IK domain end to end: the shipped panda-ik prior, the numerical baseline, tuning in
the wall scene, evaluation and the demo CLI."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mace
from mace import priors
from mace.baselines import numerical_ik
from mace.collision import ArmChecker
from mace.models import AutoregressiveIK
from mace.robots import Panda
from mace.tasks import ReachTask, scenes

BASE = scenes.BASE_POSITION


def _free_targets(n: int, seed: int, base=BASE) -> np.ndarray:
    """End-effector positions of random collision-free configurations (no obstacles)."""
    robot = Panda(base_position=base)
    q = robot.random_configurations(20 * n, seed=seed)
    collides, ee = ArmChecker(robot).check(q)
    return np.asarray(ee)[~np.asarray(collides)][:n]


def test_shipped_prior_is_a_model_conditioned_at_load_time() -> None:
    assert "panda-ik" in priors.available()
    a = priors.load("panda-ik", target=[0.0, 0.1, 0.4])
    b = priors.load("panda-ik", target=[0.1, 0.0, 0.5])
    assert isinstance(a, AutoregressiveIK) and isinstance(a, mace.Model)
    assert a.metadata["base_position"] == BASE
    assert not torch.equal(a.target, b.target)
    assert len(a.tunable_parameters()) == len(list(a.parameters())) > 0
    assert all(p.requires_grad for p in a.tunable_parameters())
    assert all(p.dtype == torch.float32 for p in a.parameters())
    with torch.no_grad():
        a.mlp.weights[0].add_(1.0)
    assert not torch.equal(a.mlp.weights[0], b.mlp.weights[0])
    c = priors.load("panda-ik").set_target([0.0, 0.1, 0.4])  # the one documented method
    assert not torch.equal(a.mlp.weights[0], c.mlp.weights[0])
    assert torch.equal(b.mlp.weights[0], c.mlp.weights[0])
    assert torch.equal(a.target, c.target)
    with pytest.raises(mace.InputError, match=r"^target: expected"):
        priors.load("panda-ik", target=[0.0, float("nan"), 0.4])
    with pytest.raises(mace.InputError, match=r"^base_position: expected"):
        priors.load("panda-ik", base_position=(0.0, 0.0))


# Measured on the shipped weights (scripts/panda_ik_training.md): the median end-effector
# error of prior samples for reachable obstacle-free targets is 0.082 m (8 targets x 256
# samples, any base; 90th percentile 0.29 m, best 3 mm); the bound leaves room for other seeds.
MEDIAN_BOUND = 0.12


@pytest.mark.parametrize("base", [BASE, (0.0, 0.0, 0.0), (0.3, -0.2, 0.0)])
def test_shipped_prior_reaches_obstacle_free_targets(base) -> None:
    targets = _free_targets(8, seed=11, base=base)
    robot = Panda(base_position=base)
    errors = []
    for t in targets:
        m = priors.load("panda-ik", target=t, base_position=base)
        q = m.sample(256, generator=torch.Generator().manual_seed(0))
        assert bool((q >= m.lower).all() and (q <= m.upper).all())
        assert bool(np.all(robot.within_limits(q.double().numpy())))
        errors.append(np.linalg.norm(np.asarray(robot.ee(q.double().numpy())) - t, axis=1))
    median = float(np.median(np.concatenate(errors)))
    assert median < MEDIAN_BOUND, median


def test_numerical_ik_solves_a_free_target() -> None:
    robot = Panda(base_position=BASE)
    target = _free_targets(1, seed=3)[0]
    sol = numerical_ik(target, [], robot, restarts=20, tol=1e-3, seed=0)
    assert sol.success and sol.q is not None
    assert sol.distance <= 1e-3
    assert 1 <= sol.tries <= 20 and sol.time_s > 0
    ee = np.asarray(robot.ee(sol.q[None]))[0]
    assert np.linalg.norm(ee - target) == pytest.approx(sol.distance, abs=1e-9)
    assert not bool(ArmChecker(robot).check(sol.q[None])[0][0])
    # a given start that already solves it is used first
    again = numerical_ik(target, [], robot, restarts=1, initial=sol.q, seed=5)
    assert again.success and again.tries == 1


def test_numerical_ik_reports_failure_for_an_unreachable_target() -> None:
    sol = numerical_ik([3.0, 0.0, 0.5], [], restarts=4, iterations=30, seed=0)
    assert not sol.success and sol.tries == 4 and sol.distance > 1.0


def test_numerical_ik_bad_input() -> None:
    with pytest.raises(mace.InputError, match="^target: expected 3 finite numbers"):
        numerical_ik([0.0, 0.0], [])
    with pytest.raises(mace.InputError, match="^target: expected 3 finite numbers"):
        numerical_ik([0.0, np.inf, 0.3], [])
    with pytest.raises(mace.InputError, match="^restarts: expected an integer ≥ 1, got 0"):
        numerical_ik([0.0, 0.0, 0.3], [], restarts=0)
    with pytest.raises(mace.InputError, match="^tol: expected a finite number > 0, got -1.0"):
        numerical_ik([0.0, 0.0, 0.3], [], tol=-1.0)
    with pytest.raises(mace.InputError, match=r"^initial: expected shape \(n, 7\), got shape"):
        numerical_ik([0.0, 0.0, 0.3], [], initial=np.zeros((2, 6)))
    with pytest.raises(mace.InputError, match="^initial: expected finite configurations"):
        numerical_ik([0.0, 0.0, 0.3], [], initial=np.full((1, 7), np.nan))
    assert issubclass(mace.InputError, ValueError)


def _collision_rate(model: AutoregressiveIK, task: ReachTask, n: int = 2048) -> float:
    q = model.sample(n, generator=torch.Generator().manual_seed(123))
    return float(np.mean(np.asarray(task.check(q.double().numpy()).collides)))


def test_short_tuning_lowers_the_collision_rate_in_the_wall_scene() -> None:
    scene = scenes.wall()
    task = ReachTask.from_scene(scene)
    prior = priors.load("panda-ik", target=scene.target)
    res = mace.tune(
        prior,
        task,
        steps=40,
        samples=128,
        resample_every=4,
        quantile=1 / 16,
        lr=3e-4,
        seed=0,
        progress=False,
    )
    before, after = _collision_rate(prior, task), _collision_rate(res.model, task)
    # measured: 0.98 -> 0.52
    assert after < before - 0.2, (before, after)


def test_scenes_by_name() -> None:
    for name in ("wall", "window", "box"):
        assert scenes.get(name).name == name
    with pytest.raises(mace.InputError, match=r"^scene: expected one of"):
        scenes.get("shelf")


def test_train_ik_checkpoints_resumes_and_exports(tmp_path) -> None:
    from mace.ik_training import IKTrainConfig, learning_rate, train_ik

    cfg = IKTrainConfig(
        n_train=3000,
        n_heldout=500,
        batch_size=64,
        iterations=6,
        warmup=2,
        hidden=16,
        layers=1,
        log_every=3,
    )
    lines: list[str] = []
    first = train_ik(cfg, tmp_path, progress=False, log=lines.append)
    assert len(first.history) == 6 and first.heldout_log_likelihood is not None
    assert any("held-out" in line for line in lines)
    more = train_ik(
        IKTrainConfig(**{**cfg.__dict__, "iterations": 9}),
        tmp_path,
        resume=True,
        progress=False,
        log=lines.append,
    )
    assert len(more.history) == 9 and more.history[:6] == first.history
    m = AutoregressiveIK.load(tmp_path / "panda-ik.pt")
    assert m.metadata["iterations_done"] == 9
    assert m.sample(4, torch.zeros(3)).shape == (4, 7)
    assert learning_rate(cfg, 0) == pytest.approx(cfg.lr / 2)
    assert learning_rate(cfg, cfg.iterations) == pytest.approx(cfg.lr * cfg.final_lr_fraction)
    with pytest.raises(mace.InputError, match="batch_size"):
        train_ik(IKTrainConfig(batch_size=0), None, progress=False)
    with pytest.raises(mace.InputError, match="cannot resume"):
        other = IKTrainConfig(**{**cfg.__dict__, "lr": 0.1})
        train_ik(other, tmp_path, resume=True, progress=False)


# ------------------------------------------------------------------ the wall's feasible target


def test_wall_reference_target_is_the_seeds() -> None:
    ref = scenes.wall(target="reference")
    assert ref.name == "wall"
    np.testing.assert_array_equal(ref.target, [-0.17, 0.0, 0.56])
    assert not ref.target.flags.writeable


def test_wall_default_target_is_the_feasible_one_nearby() -> None:
    default, ref = scenes.wall(), scenes.wall(target="reference")
    assert default.name == "wall" and scenes.get("wall").name == "wall"
    np.testing.assert_array_equal(scenes.get("wall").target, default.target)
    np.testing.assert_array_equal(scenes.wall(target="feasible").target, default.target)
    assert default.obstacles == ref.obstacles
    moved = float(np.linalg.norm(default.target - ref.target))
    assert 0.0 < moved <= 0.1, moved  # scripts/wall_target_search.py: 80 mm
    explicit = scenes.wall(target=(0.1, 0.2, 0.3))
    np.testing.assert_array_equal(explicit.target, [0.1, 0.2, 0.3])
    assert explicit.name == "wall" and not explicit.target.flags.writeable


@pytest.mark.parametrize("bad", ["nearest", "", (0.0, 0.0), [0.0, np.nan, 0.5], None, 3.0])
def test_wall_bad_target(bad) -> None:
    with pytest.raises(mace.InputError, match=r"^target: expected "):
        scenes.wall(target=bad)


def test_wall_feasible_target_has_collision_free_solutions_per_pybullet() -> None:
    pytest.importorskip("pybullet")
    from mace._bullet import BulletWorld
    from mace.baselines import damped_least_squares

    sc = scenes.wall()
    robot = sc.robot
    # scripts/wall_target_search.py's first batch of starts: 17 of 1024 solutions free
    q, dist = damped_least_squares(robot, sc.target, robot.random_configurations(1200, seed=1))
    qs = q[dist <= 1e-3]
    assert len(qs) >= 1000
    free = 0
    with BulletWorld(robot, sc.obstacles, floor=True) as world:
        for qi in qs:
            world.set(qi)
            hit = world.hits_boxes() or world.hits_floor()
            free += not (hit or world.hits_itself(robot.self_collision_pairs))
    assert free >= 1
