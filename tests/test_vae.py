"""The point-cloud VAE, its training, the MACE-VAE wrapper and the shipped "boxes" prior."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch
from torch import nn

import mace
import mace.priors
from mace.data import boxes
from mace.models import LatentPriorVAE, LatentSamples, PointCloudVAE
from mace.models.vae import chamfer_distance
from mace.training import TrainConfig, train_vae

#: Mean reconstruction Chamfer (k = 1, squared distances summed over both clouds' 2048 points)
#: of the shipped prior (8368 iterations), measured after training: 2.00 on the 256 held-out
#: boxes of the training run, 1.77 (max 4.15) on the 32 unseen boxes of
#: test_shipped_prior_reconstructs_boxes (a wrong box of the same generator: 85.7). The
#: threshold leaves ~35% slack. (The 6200-iteration prior: 2.68 and 2.20.)
SHIPPED_RECON_THRESHOLD = 2.4

TINY = dict(encoder_channels=(16, 32), encoder_hidden=32, decoder_channels=(32, 64))


def tiny_vae(points: int = 128, latent: int = 8, seed: int = 0) -> PointCloudVAE:
    torch.manual_seed(seed)
    return PointCloudVAE(latent_dim=latent, num_points=points, **TINY)


def brute_chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = torch.cdist(a, b).square()
    return d.min(dim=2).values.sum(1) + d.min(dim=1).values.sum(1)


# ------------------------------------------------------------------------------ model


def test_seed_architecture_shapes() -> None:
    torch.manual_seed(0)
    vae = PointCloudVAE()
    linears = [m for m in vae.encoder.point_layers]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (3, 64),
        (64, 128),
        (128, 256),
        (256, 256),
        (256, 512),
    ]
    assert (vae.encoder.fc.in_features, vae.encoder.fc.out_features) == (512, 256)
    dec = [(m.in_features, m.out_features) for m in vae.decoder.layers]
    assert dec == [(128, 64), (64, 128), (128, 512), (512, 1024), (1024, 2048 * 3)]
    x = torch.from_numpy(boxes(2, 300, seed=0))  # the encoder takes any number of points
    mu, logvar = vae.encode(x)
    assert mu.shape == logvar.shape == (2, 128)
    recon, mu2, logvar2, z = vae(x)
    assert recon.shape == (2, 2048, 3) and z.shape == (2, 128)
    assert vae.sample(3).shape == (3, 2048, 3)
    assert vae.config["latent_dim"] == 128 and vae.config["sigma_z"] == 1.0


def test_encoder_is_permutation_invariant() -> None:
    vae = tiny_vae()
    x = torch.from_numpy(boxes(2, 128, seed=1))
    perm = torch.randperm(128)
    torch.testing.assert_close(vae.encode(x)[0], vae.encode(x[:, perm])[0])


def test_chamfer_matches_brute_force_and_gradient() -> None:
    g = torch.Generator().manual_seed(0)
    a = torch.randn(3, 50, 3, generator=g, requires_grad=True)
    b = torch.randn(3, 70, 3, generator=g, requires_grad=True)
    got = chamfer_distance(a, b)
    ref = brute_chamfer(a, b)
    torch.testing.assert_close(got, ref)
    ga, gb = torch.autograd.grad(got.sum(), (a, b))
    ra, rb = torch.autograd.grad(ref.sum(), (a, b))
    torch.testing.assert_close(ga, ra)
    torch.testing.assert_close(gb, rb)


def test_kl_matches_torch_distributions() -> None:
    vae = tiny_vae()
    vae.sigma_z = 0.7
    mu, logvar = torch.randn(4, 8), torch.randn(4, 8)
    q = torch.distributions.Normal(mu, (0.5 * logvar).exp())
    p = torch.distributions.Normal(torch.zeros(8), torch.full((8,), 0.7))
    ref = torch.distributions.kl_divergence(q, p).sum(-1)
    torch.testing.assert_close(vae.kl_divergence(mu, logvar), ref)


def test_bad_shapes() -> None:
    vae = tiny_vae()
    with pytest.raises(mace.InputError, match=r"^x: expected shape \(B, N>0, 3\), got shape"):
        vae.encode(torch.zeros(2, 10, 2))
    with pytest.raises(mace.InputError, match=r"^z: expected shape \(B, 8\), got shape \(2, 9\)"):
        vae.decode(torch.zeros(2, 9))


# --------------------------------------------------------------------------- training


def tiny_config(**kw: object) -> TrainConfig:
    base = dict(
        n_train=32,
        n_heldout=8,
        points=128,
        encoder_points=64,
        latent_dim=8,
        batch_size=16,
        lr=1e-3,
        iterations=40,
        log_every=0,
        model=TINY,
        threads=None,
    )
    base.update(kw)
    return TrainConfig(**base)  # type: ignore[arg-type]


def test_training_lowers_the_loss(tmp_path) -> None:
    result = train_vae(tiny_config(), tmp_path, progress=False)
    losses = [h["loss"] for h in result.history]
    assert len(losses) == 40
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])
    assert result.heldout_chamfer is not None and np.isfinite(result.heldout_chamfer)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["iterations"] == 40
    loaded = PointCloudVAE.load(tmp_path / "boxes.pt")
    assert loaded.metadata["iterations_done"] == 40
    x = torch.from_numpy(boxes(4, 128, seed=99))
    torch.testing.assert_close(
        loaded.reconstruct(x), result.model.reconstruct(x), atol=0.02, rtol=0.02
    )


def test_resume_continues_exactly(tmp_path) -> None:
    straight = train_vae(tiny_config(iterations=12), tmp_path / "a", progress=False)
    train_vae(tiny_config(iterations=7), tmp_path / "b", progress=False)
    resumed = train_vae(tiny_config(iterations=12), tmp_path / "b", resume=True, progress=False)
    assert len(resumed.history) == 12
    for p, q in zip(straight.model.parameters(), resumed.model.parameters(), strict=True):
        torch.testing.assert_close(p, q)
    with pytest.raises(mace.InputError, match="differ"):
        train_vae(tiny_config(lr=0.5), tmp_path / "b", resume=True, progress=False)


def test_sigterm_stops_with_a_checkpoint(tmp_path) -> None:
    import os
    import signal

    before = signal.getsignal(signal.SIGTERM)

    def log(line: str) -> None:
        if line.startswith("it 2/"):
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(KeyboardInterrupt):
        train_vae(tiny_config(iterations=10, log_every=2), tmp_path, progress=False, log=log)
    assert signal.getsignal(signal.SIGTERM) is before
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["iteration"] == 2
    resumed = train_vae(tiny_config(iterations=4), tmp_path, resume=True, progress=False)
    assert len(resumed.history) == 4


def test_cli_train_boxes(tmp_path, capsys) -> None:
    from mace.cli import main

    out = tmp_path / "run"
    argv = ["train", "boxes", "--out", str(out), "--iterations", "2", "--n-train", "8"]
    argv += ["--n-heldout", "4", "--points", "64", "--batch-size", "4", "--encoder-points", "32"]
    argv += ["--no-progress", "--threads", "1", "--export", str(tmp_path / "w.pt")]
    assert main(argv) == 0
    assert (out / "checkpoint.pt").exists() and (tmp_path / "w.pt").exists()
    assert "held-out Chamfer" in capsys.readouterr().out
    assert main([*argv[:-2], "--iterations", "3", "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["iterations"] == 3


def test_export_is_compact_and_weights_only(tmp_path) -> None:
    torch.manual_seed(0)
    vae = PointCloudVAE(latent_dim=8, num_points=128, decoder_channels=(16, 512))
    path = vae.export(tmp_path / "w.pt", metadata={"note": "x"})
    payload = torch.load(path, weights_only=True)
    assert payload["format"] == "mace-pointcloud-vae/2"
    packed = payload["packed"]
    # matrices of ≥ 65536 entries are int8 with per-row scales, the rest float16
    big = {k for k, v in vae.state_dict().items() if v.ndim == 2 and v.numel() >= 65536}
    assert "decoder.layers.2.weight" in big and set(packed["int8"]) == big
    assert packed["int8"]["decoder.layers.2.weight"]["q"].dtype == torch.int8
    assert all(v.dtype == torch.float16 for v in packed["tensors"].values())
    loaded = PointCloudVAE.load(path)
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    assert loaded.metadata["note"] == "x" and not loaded.training
    for name, p in vae.state_dict().items():
        q = loaded.state_dict()[name]
        # int8: half a quantisation step of the row's max; float16: relative 1e-3
        tol = p.abs().amax(dim=-1, keepdim=True) / 254 + 1e-6 if p.ndim == 2 else 1e-3
        assert bool(((q - p).abs() <= tol + 1e-3 * p.abs()).all()), name


def test_version_1_weights_still_load(tmp_path) -> None:
    vae = tiny_vae()
    state = {k: v.half() for k, v in vae.state_dict().items()}
    payload = {"format": "mace-pointcloud-vae/1", "config": vae.config, "state_dict": state}
    torch.save(payload, tmp_path / "old.pt")
    loaded = PointCloudVAE.load(tmp_path / "old.pt")
    for name, p in vae.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], p.half().float())
    torch.save({"format": "something-else/1"}, tmp_path / "bad.pt")
    with pytest.raises(mace.InputError, match="not a mace pointcloud-vae weights file"):
        PointCloudVAE.load(tmp_path / "bad.pt")


# ------------------------------------------------------------------------- MACE-VAE


@pytest.fixture()
def prior() -> LatentPriorVAE:
    return LatentPriorVAE(tiny_vae())


def test_latent_prior_is_frozen_with_tunable_latent(prior: LatentPriorVAE) -> None:
    assert prior.tunable_parameters() == [prior.mu, prior.log_sigma]
    assert all(not p.requires_grad for p in prior.vae.parameters())
    torch.testing.assert_close(prior.mu.detach(), torch.zeros(8))
    torch.testing.assert_close(prior.sigma.detach(), torch.ones(8))
    prior.train()
    assert not prior.vae.training


def test_sample_and_index(prior: LatentPriorVAE) -> None:
    draw = prior.sample(10)
    assert isinstance(draw, LatentSamples) and len(draw) == 10
    assert draw.points.shape == (10, 128, 3) and draw.z.shape == (10, 8)
    assert not draw.points.requires_grad
    torch.testing.assert_close(draw.points, prior.vae.decode(draw.z))
    sub = draw[torch.tensor([3, 1, 3])]
    assert len(sub) == 3
    torch.testing.assert_close(sub.z[0], draw.z[3])
    assert len(draw[2:5]) == 3 and len(draw[draw.z[:, 0] > 0]) == int((draw.z[:, 0] > 0).sum())
    assert len(draw[4]) == 1
    torch.testing.assert_close(sub[torch.tensor([1])].z, draw.z[[1]])


def test_cat_keeps_a_shared_cache(prior: LatentPriorVAE) -> None:
    prior.proxy = "encoder"
    draw = prior.sample(6)
    both = LatentSamples.cat([draw[torch.tensor([0, 1])], draw[torch.tensor([4])]])
    assert len(both) == 3 and both.cache is draw.cache
    prior.log_prob(both)
    assert draw.cache is not None and draw.cache.encoded == 3
    mixed = LatentSamples.cat([draw[:2], prior.sample(2)])
    assert len(mixed) == 4 and mixed.cache is None


def test_latent_log_prob_matches_torch_and_is_differentiable(prior: LatentPriorVAE) -> None:
    with torch.no_grad():
        prior.mu.normal_()
        prior.log_sigma.uniform_(-1, 0.5)
    draw = prior.sample(16)
    lp = prior.log_prob(draw)
    ref = torch.distributions.Independent(
        torch.distributions.Normal(prior.mu, prior.log_sigma.exp()), 1
    ).log_prob(draw.z)
    torch.testing.assert_close(lp, ref)
    torch.testing.assert_close(lp, prior.distribution().log_prob(draw.z))
    gmu, gls = torch.autograd.grad(-lp.mean(), prior.tunable_parameters())
    assert torch.isfinite(gmu).all() and gmu.abs().sum() > 0 and gls.abs().sum() > 0


def test_encoder_proxy_is_minus_kl_and_cached(prior: LatentPriorVAE) -> None:
    calls = []
    encoder_forward = prior.vae.encoder.forward

    def counting(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        calls.append(len(x))
        return encoder_forward(x)

    prior.vae.encoder.forward = counting  # type: ignore[method-assign]
    prior.proxy = "encoder"
    draw = prior.sample(32)
    assert calls == []  # lazily: nothing encoded at sample time
    elites = draw[torch.tensor([0, 5, 7])]
    lp = prior.log_prob(elites)
    assert sum(calls) == 3
    mu_q, logvar_q = encoder_forward(draw.points[[0, 5, 7]])
    q = torch.distributions.Normal(mu_q, (0.5 * logvar_q).exp())
    p = torch.distributions.Normal(prior.mu, prior.sigma)
    torch.testing.assert_close(lp, -torch.distributions.kl_divergence(q, p).sum(-1))
    # later gradient steps on the same draw never re-encode those clouds
    for _ in range(5):
        loss = -prior.log_prob(elites).mean()
        loss.backward()
    assert sum(calls) == 3
    assert prior.mu.grad is not None and prior.log_sigma.grad is not None
    # another minibatch of the same draw encodes only the new clouds
    prior.log_prob(draw[torch.tensor([5, 8, 9, 8])])
    assert sum(calls) == 5
    prior.log_prob(draw)
    assert sum(calls) == 32 and prior.encoded_clouds == 32
    assert draw.posterior is not None
    # eager encoding at sample time, and raw tensors (no cache: encoded every call)
    calls.clear()
    draw2 = prior.sample(4, encode=True)
    assert sum(calls) == 4
    prior.log_prob(draw2)
    assert sum(calls) == 4
    prior.log_prob(draw2.points)
    assert sum(calls) == 8


def test_raw_tensor_log_prob_and_copy(prior: LatentPriorVAE) -> None:
    x = prior.sample(5).points
    for proxy in ("latent", "encoder"):
        prior.proxy = proxy  # type: ignore[assignment]
        lp = prior.log_prob(x)
        assert lp.shape == (5,) and lp.requires_grad
    with pytest.raises(mace.InputError, match="^proxy: expected one of 'latent', 'encoder'"):
        prior.proxy = "other"  # type: ignore[assignment]
    twin = copy.deepcopy(prior)
    with torch.no_grad():
        twin.mu.add_(1.0)
    assert prior.mu.abs().sum() == 0
    prior.reset()
    assert isinstance(prior, nn.Module)


# ----------------------------------------------------------------------- shipped prior


@pytest.fixture(scope="module")
def shipped() -> LatentPriorVAE:
    return mace.priors.load("boxes")


def test_shipped_prior_loads_frozen(shipped: LatentPriorVAE) -> None:
    assert isinstance(shipped, LatentPriorVAE)
    assert shipped.vae.config["latent_dim"] == 128 and shipped.vae.sigma_z == 1.0
    assert not shipped.vae.training
    assert all(not p.requires_grad for p in shipped.vae.parameters())
    assert all(p.dtype == torch.float32 for p in shipped.parameters())
    torch.testing.assert_close(shipped.sigma.detach(), torch.ones(128))
    assert shipped.proxy == "latent"
    path = mace.priors.WEIGHTS_DIR / "boxes.pt"
    assert path.stat().st_size <= 15e6
    meta = shipped.vae.metadata
    assert meta["train"]["beta_kl"] == 0.1 and meta["train"]["n_train"] == 10_000
    # a fresh copy per load
    other = mace.priors.load("boxes", proxy="encoder")
    assert other.proxy == "encoder" and other.vae is not shipped.vae
    with pytest.raises(mace.InputError, match=r"^name: expected one of"):
        mace.priors.load("no-such-prior")


def test_shipped_prior_reconstructs_boxes(shipped: LatentPriorVAE) -> None:
    x = torch.from_numpy(boxes(32, 2048, seed=2024))  # boxes it never saw
    recon = shipped.vae.reconstruct(x)
    cd = chamfer_distance(recon, x)
    assert float(cd.mean()) < SHIPPED_RECON_THRESHOLD
    # a random other box is much farther than the reconstruction
    assert float(chamfer_distance(recon, x.roll(1, dims=0)).mean()) > 3 * float(cd.mean())


def test_shipped_prior_samples_look_like_boxes(shipped: LatentPriorVAE) -> None:
    torch.manual_seed(0)
    pts = shipped.sample(16).points
    assert torch.isfinite(pts).all()
    # resting on the floor, inside the generator's size range
    zmin = pts[..., 2].min(dim=1).values
    assert zmin.abs().max() < 0.1
    radius = pts[..., :2].norm(dim=-1).max(dim=1).values
    assert radius.max() < 0.9
