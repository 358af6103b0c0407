"""mace.models.cvae.ContactCVAE: shapes, the loss and sampling (no long training)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mace

pytest.importorskip("mace.models.vae")

from mace.data import airplanes  # noqa: E402
from mace.models.cvae import ContactCVAE, contact_condition  # noqa: E402
from mace.scoring import finger_contacts  # noqa: E402
from mace.tasks.grasp import DEFAULT_FINGERS, GraspTask  # noqa: E402


@pytest.fixture(scope="module")
def batch():
    x = torch.from_numpy(airplanes(4, points=256, seed=0))
    points, _, hit = finger_contacts(x, DEFAULT_FINGERS, 0.04)
    return x, contact_condition(points, hit)


def small(**kw):
    torch.manual_seed(0)
    return ContactCVAE(
        fingers=5,
        latent_dim=16,
        num_points=256,
        encoder_channels=(16, 32),
        encoder_hidden=32,
        decoder_channels=(32, 64),
        condition_hidden=(32,),
        **kw,
    )


def test_condition_encodes_points_and_misses():
    pts = torch.tensor([[[1.0, 2.0, 3.0], [float("nan")] * 3]])
    c = contact_condition(pts, torch.tensor([[True, False]]))
    assert c.tolist() == [[1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0]]
    assert contact_condition(pts[0], torch.tensor([True, False])).shape == (1, 8)
    with pytest.raises(mace.InputError):
        contact_condition(pts, torch.tensor([True]))


def test_shapes_loss_and_gradients(batch):
    x, c = batch
    model = small()
    assert c.shape == (4, 20)
    mu, logvar = model.prior(c)
    assert mu.shape == (4, 16) and logvar.shape == (4, 16)
    out = model.loss(x, c)
    assert out.loss.ndim == 0 and torch.isfinite(out.loss) and out.kl >= 0
    out.loss.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert model.prior_mu.weight.grad.abs().sum() > 0  # the condition encoder learns


def test_kl_is_zero_for_identical_gaussians_and_positive_otherwise():
    mu, lv = torch.randn(3, 8), torch.randn(3, 8)
    assert torch.allclose(ContactCVAE.kl(mu, lv, mu, lv), torch.zeros(3), atol=1e-6)
    assert (ContactCVAE.kl(mu, lv, mu + 1, lv) > 0).all()


def test_sampling_and_a_few_steps_reduce_the_loss(batch):
    x, c = batch
    model = small()
    s = model.sample(c[0], 3)
    assert s.shape == (3, 256, 3)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(0)
    first = model.loss(x, c, generator=g).loss.item()
    for _ in range(15):
        opt.zero_grad()
        model.loss(x, c, generator=g).loss.backward()
        opt.step()
    assert model.loss(x, c, generator=g).loss.item() < first
    # Samples can be scored by the task directly.
    task = GraspTask(x[0].numpy())
    scores = task.score(model.sample(c[0], 4))
    assert scores.shape == (4,) and ((scores >= 0) & (scores <= 1)).all()


def test_bad_condition_shape(batch):
    x, c = batch
    with pytest.raises(mace.InputError, match="^c: "):
        small().prior(c[:, :7])
    with pytest.raises(mace.InputError, match="^c: "):
        small().sample(c, 2)
    assert np.isfinite(small().sample(c[0], 0).numpy()).all()
