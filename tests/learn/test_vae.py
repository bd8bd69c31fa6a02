"""Transformer-VAE base policy: shapes, the KL term, the fast act path, learning, checkpoints."""

from __future__ import annotations

import math

import pytest
import torch

from flysquirrel.errors import ConfigError, DataError
from flysquirrel.learn.vae import (
    KIND,
    STD_FLOOR,
    TransformerVae,
    VaeConfig,
    checkpoint_dict,
    kl_divergence,
    load_base_policy,
    save_base_policy,
    sinusoidal_encoding,
    vae_loss,
)
from flysquirrel.paper import HISTORY
from flysquirrel.tasks.brake import STATE_DIM


def _model(seed: int = 0, **cfg) -> TransformerVae:
    torch.manual_seed(seed)
    return TransformerVae(VaeConfig(**cfg))


def test_shapes():
    model = _model()
    out = model(torch.randn(5, HISTORY, STATE_DIM))
    assert out["action"].shape == (5,)
    assert out["mu"].shape == (5, 32) and out["logvar"].shape == (5, 32)
    assert model.act(torch.randn(7, HISTORY, STATE_DIM)).shape == (7,)
    with pytest.raises(ValueError, match=r"expected windows \(B, 3, 12\)"):
        model(torch.randn(5, HISTORY, STATE_DIM - 1))


def test_kl_matches_hand_formula():
    # KL = -1/2 sum(1 + lv - mu^2 - e^lv) over batch and latent:
    #   (mu 1, lv 0): -1/2 (1 + 0 - 1 - 1) = 0.5
    #   (mu 0, lv ln 4): -1/2 (1 + 1.386294 - 0 - 4) = 0.806853
    #   (mu 0, lv 0) twice: 0                                          total 1.306853
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(4.0)], [0.0, 0.0]])
    assert kl_divergence(mu, logvar).item() == pytest.approx(0.5 + 0.5 * (3.0 - math.log(4.0)), rel=1e-6)
    # loss = mean((a_hat - a)^2) + w KL: mse of (0.1, -0.3) errors = (0.01 + 0.09) / 2 = 0.05
    out = {"action": torch.tensor([0.6, 0.2]), "mu": mu, "logvar": logvar}
    loss, mse, kl = vae_loss(out, torch.tensor([0.5, 0.5]), kl_weight=0.1)
    assert mse.item() == pytest.approx(0.05, rel=1e-6)
    assert loss.item() == pytest.approx(0.05 + 0.1 * 1.306853, rel=1e-6)
    # weights (3, 1): mse = (3 * 0.01 + 1 * 0.09) / 4 = 0.03; 'mean' KL: 1.306853 / batch 2
    loss, mse, kl = vae_loss(
        out, torch.tensor([0.5, 0.5]), kl_weight=0.1, weight=torch.tensor([3.0, 1.0]), kl_reduction="mean"
    )
    assert mse.item() == pytest.approx(0.03, rel=1e-6) and kl.item() == pytest.approx(1.306853, rel=1e-6)
    assert loss.item() == pytest.approx(0.03 + 0.1 * 1.306853 / 2, rel=1e-6)
    with pytest.raises(ConfigError, match="kl_reduction"):
        vae_loss(out, torch.tensor([0.5, 0.5]), kl_weight=0.1, kl_reduction="batch")


def test_sinusoidal_encoding():
    pe = sinusoidal_encoding(5, 32)
    assert torch.equal(pe[0], torch.tensor([0.0, 1.0] * 16))  # sin 0, cos 0: the decoder's time query
    # PE[1, 2] = sin(1 / 10000^(2/32)) = sin(0.562341) = 0.533168
    assert pe[1, 0].item() == pytest.approx(math.sin(1.0)) and pe[1, 1].item() == pytest.approx(math.cos(1.0))
    assert pe[1, 2].item() == pytest.approx(math.sin(10000 ** (-2 / 32)), rel=1e-6)


@pytest.fixture(autouse=True)
def one_thread():
    # tiny batches gain nothing from threads, and threads spin badly on a busy 2-core machine
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_written_out_layers_equal_torch_modules():
    model = _model(3)
    model.set_normalization(torch.linspace(-1, 1, STATE_DIM), torch.linspace(0.5, 2, STATE_DIM))
    x = 3.0 * torch.randn(300, HISTORY, STATE_DIM)
    model.eval()
    with torch.no_grad():
        ref = model.reference_forward(x)  # through nn.TransformerEncoder / nn.TransformerDecoder
        gain = 2.0 / (ref.max() - ref.min())  # a' = 0.5 + gain (a - median): outputs past both clip bounds
        model.head.weight *= gain
        model.head.bias.copy_(gain * (model.head.bias - ref.median()) + 0.5)
        ref = model.reference_forward(x)
        torch.testing.assert_close(model(x)["action"], ref, atol=1e-5, rtol=0)
    assert ref.min() < 0 < 1 < ref.max()
    torch.testing.assert_close(model.act(x), ref.clamp(0, 1), atol=1e-5, rtol=0)
    model.train()  # act is the deterministic policy in either mode and leaves the mode alone
    torch.testing.assert_close(model.act(x), ref.clamp(0, 1), atol=1e-5, rtol=0)
    assert model.training
    # training mode without dropout: the same function and the same gradients
    plain = _model(4, dropout=0.0).train()
    ours, ref = plain.decode(plain.encode(x)[0]), plain.reference_forward(x)
    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=0)
    params = list(plain.parameters())
    grads = [torch.autograd.grad(out.square().sum(), params, allow_unused=True) for out in (ours, ref)]
    for g_ours, g_ref in zip(*grads, strict=True):
        if g_ref is not None:  # the sigma token's own path only feeds logvar, unused here
            torch.testing.assert_close(g_ours, g_ref, atol=1e-4, rtol=1e-4)


def test_normalization_is_inside_the_model():
    model = _model(1).eval()
    x = torch.randn(10, HISTORY, STATE_DIM)
    shift, scale = torch.arange(STATE_DIM, dtype=torch.float32), torch.full((STATE_DIM,), 3.0)
    model.set_normalization(shift, scale)
    # raw states x * 3 + shift normalise back to x
    torch.testing.assert_close(model.act(x * scale + shift), _model(1).eval().act(x), atol=1e-5, rtol=0)
    model.set_normalization(torch.zeros(STATE_DIM), torch.zeros(STATE_DIM))
    assert torch.all(model.state_std == STD_FLOOR)


def test_overfits_a_tiny_set():
    # 64 windows, a = sigmoid(2 (s_t[0] - s_{t-2}[1])): a smooth function of the window
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(64, HISTORY, STATE_DIM, generator=gen)
    a = torch.sigmoid(2.0 * (x[:, 2, 0] - x[:, 0, 1]))
    model = _model(0, dropout=0.0)  # the architecture can fit; dropout only slows the tiny fit down
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    for _ in range(300):
        loss, _, _ = vae_loss(model(x), a, kl_weight=model.config.kl_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert ((model.act(x) - a) ** 2).mean().item() < 1e-3


def test_same_seed_same_weights():
    def train(seed: int) -> dict:
        torch.manual_seed(seed)
        model = TransformerVae()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
        x, a = torch.randn(32, HISTORY, STATE_DIM), torch.rand(32)
        for _ in range(5):  # dropout and z noise draw from the seeded global RNG
            loss, _, _ = vae_loss(model(x), a, kl_weight=1e-6)
            opt.zero_grad()
            loss.backward()
            opt.step()
        return model.state_dict()

    first, second, other = train(4), train(4), train(5)
    assert all(torch.equal(first[k], second[k]) for k in first)
    assert not all(torch.equal(first[k], other[k]) for k in first)


def test_config_checks():
    with pytest.raises(ConfigError, match="must divide"):
        VaeConfig(heads=5)
    with pytest.raises(ConfigError, match="must equal vae.d_model"):
        VaeConfig(latent=16)


def test_checkpoint_round_trip(tmp_path):
    model = _model(2, dropout=0.2)
    model.set_normalization(torch.arange(STATE_DIM, dtype=torch.float32), torch.full((STATE_DIM,), 2.0))
    save_base_policy(model, tmp_path / "model.pt", metrics={"val_mse": 1.5e-4})
    raw = torch.load(tmp_path / "model.pt", weights_only=True)  # plain content
    assert raw["kind"] == KIND and raw["metrics"]["val_mse"] == 1.5e-4 and raw["config"]["dropout"] == 0.2
    assert raw["norm"]["std"] == [2.0] * STATE_DIM
    loaded = load_base_policy(tmp_path / "model.pt")
    assert not loaded.training and not any(p.requires_grad for p in loaded.parameters())
    assert loaded.config == model.config
    x = torch.randn(20, HISTORY, STATE_DIM)
    assert torch.equal(loaded.act(x), model.act(x))


def test_load_rejects_other_files(tmp_path):
    torch.save({"kind": "flysquirrel.ppo/1"}, tmp_path / "ppo.pt")
    with pytest.raises(DataError, match=r"ppo\.pt: not a base-policy checkpoint \(kind 'flysquirrel.ppo/1'"):
        load_base_policy(tmp_path / "ppo.pt")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DataError, match=r"notes\.txt: unreadable as a torch checkpoint"):
        load_base_policy(tmp_path / "notes.txt")
    with pytest.raises(DataError, match="no such base-policy file"):
        load_base_policy(tmp_path / "missing.pt")
    ckpt = checkpoint_dict(_model())
    ckpt["norm"]["state_names"] = ckpt["norm"]["state_names"][:11]
    torch.save(ckpt, tmp_path / "eleven.pt")
    with pytest.raises(DataError, match=r"observation mismatch \(checkpoint has 11 states"):
        load_base_policy(tmp_path / "eleven.pt")
    ckpt = checkpoint_dict(_model())
    ckpt["state_dict"]["embed.weight"] = torch.zeros(32, 11)
    torch.save(ckpt, tmp_path / "width.pt")
    with pytest.raises(DataError, match="inconsistent base-policy checkpoint"):
        load_base_policy(tmp_path / "width.pt")
