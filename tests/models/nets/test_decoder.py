from dataclasses import replace

import torch

from models.nets.decoder import BoundaryAwareDecoder
from models.nets.encoder import Encoded


def _encoded(cfg, b=2, m=20):
    return Encoded(torch.randn(b, m, 3), torch.randn(b, m, cfg.latent_dim))


def test_decoder_output_shape(tiny):
    dec = BoundaryAwareDecoder(tiny)
    out = dec(_encoded(tiny), torch.randn(2, 11, 3), torch.randint(0, 20, (2, 11, tiny.decoder_k)))
    assert out.shape == (2, 11)


def test_decoder_alpha_starts_at_one(tiny):
    dec = BoundaryAwareDecoder(tiny)
    assert dec.alpha.item() == 1.0
    assert dec.w.out_features == tiny.heads and dec.u.out_features == tiny.heads


def test_decoder_no_ba_removes_alpha_and_u(tiny):
    full = {n for n, _ in BoundaryAwareDecoder(tiny).named_parameters()}
    ab = {n for n, _ in BoundaryAwareDecoder(replace(tiny, no_ba=True)).named_parameters()}
    assert full - ab == {"alpha", "u.weight", "u.bias"}


def test_decoder_boundary_term_changes_output(tiny):
    torch.manual_seed(0)
    dec = BoundaryAwareDecoder(tiny)
    enc = _encoded(tiny)
    q = torch.randn(2, 5, 3)
    idx = torch.randint(0, 20, (2, 5, tiny.decoder_k))
    a = dec(enc, q, idx)
    with torch.no_grad():
        dec.alpha.fill_(0.0)
    assert not torch.allclose(a, dec(enc, q, idx))


def test_decoder_split_first_layer_equals_the_concatenated_form(tiny):
    torch.manual_seed(1)
    dec = BoundaryAwareDecoder(tiny)
    enc = _encoded(tiny)
    idx = torch.randint(0, 20, (2, 7, tiny.decoder_k))
    offset = torch.randn(2, 7, tiny.decoder_k, 3)
    zp = torch.gather(enc.features, 1, idx.reshape(2, -1, 1).expand(-1, -1, tiny.latent_dim)).reshape(
        2, 7, tiny.decoder_k, tiny.latent_dim
    )
    plain = dec.relative(torch.cat([zp, offset], dim=-1))
    assert torch.allclose(dec._relative(enc.features, idx, offset), plain, atol=1e-5)
    # and the gradient reaches the first layer's feature and offset columns alike
    dec._relative(enc.features, idx, offset).sum().backward()
    grad = dec.relative.net[0].weight.grad
    assert grad[:, : tiny.latent_dim].abs().sum() > 0 and grad[:, tiny.latent_dim :].abs().sum() > 0
