"""mace.models.cvae.ContactCVAE: shapes, the loss and sampling (no long training)."""

from __future__ import annotations

import dataclasses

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
    with pytest.raises(mace.InputError, match=r"^c: expected a condition of shape \(B, 20\)"):
        small().prior(c[:, :7])
    with pytest.raises(mace.InputError, match=r"^c: expected one condition, .* got shape"):
        small().sample(c, 2)
    assert np.isfinite(small().sample(c[0], 0).numpy()).all()


def test_export_load_round_trip(tmp_path):
    m = small()
    path = m.export(tmp_path / "c.pt", metadata={"note": "y"})
    loaded = ContactCVAE.load(path)
    assert loaded.config == m.config and loaded.metadata["note"] == "y"
    assert loaded.metadata["format"] == "mace-contact-cvae/2" and not loaded.training
    for name, p in m.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], p, atol=2e-3, rtol=2e-3)
    with pytest.raises(mace.InputError, match="contact-cvae"):
        from mace.models import PointCloudVAE

        PointCloudVAE(latent_dim=8, num_points=16).export(tmp_path / "v.pt")
        ContactCVAE.load(tmp_path / "v.pt")


def test_training_presets_follow_the_seed():
    from mace.domains.completion.train import BOXES
    from mace.domains.grasp.train import AIRPLANES, AIRPLANES_CVAE
    from mace.training import TrainConfig

    a = AIRPLANES
    assert (a.dataset, a.sigma_z, a.beta_rec, a.beta_kl, a.lr, a.batch_size) == (
        "airplanes",
        0.2,
        50.0,
        1.0,
        5e-4,
        64,
    )
    assert abs(a.rotation - np.pi / 4) < 1e-12 and not a.conditional
    assert a.n_train == 4000 and a.iterations == 2000 and a.kl_warmup == 300
    c = AIRPLANES_CVAE
    assert c.conditional and c.lr == 2e-4 and c.beta_kl == 1.0 and c.kl_warmup == 0
    assert BOXES == TrainConfig()


def test_train_cvae_on_contacts_lowers_the_loss_and_exports(tmp_path):
    from mace.training import train_vae

    model = dict(
        encoder_channels=(16, 32),
        encoder_hidden=32,
        decoder_channels=(32, 64),
        condition_hidden=(32,),
    )
    from mace.domains.grasp.train import AIRPLANES_CVAE

    config = dataclasses.replace(
        AIRPLANES_CVAE,
        n_train=8,
        n_heldout=4,
        points=128,
        encoder_points=64,
        latent_dim=8,
        batch_size=8,
        iterations=30,
        threads=1,
        log_every=0,
        model=model,
        lr=2e-3,
    )
    r = train_vae(config, tmp_path, progress=False)
    losses = [h["loss"] for h in r.history]
    assert np.mean(losses[-5:]) < np.mean(losses[:5])
    assert isinstance(r.model, ContactCVAE) and r.heldout_chamfer is not None
    loaded = ContactCVAE.load(tmp_path / "airplanes-cvae.pt")
    assert loaded.config["num_points"] == 128 and loaded.fingers == 5
