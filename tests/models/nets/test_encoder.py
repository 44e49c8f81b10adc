from dataclasses import replace

import numpy as np
import torch

from models.nets.encoder import DeformableConv, FKAConv, FKAConvLSADCEncoder, HybridConv, LocalSelfAttention
from models.nets.graph import build_encoder_graph, collate_graphs

from .conftest import make_inputs, sphere_points


def test_fkaconv_shapes():
    conv = FKAConv(5, 7, kernel_size=4)
    out = conv(torch.randn(2, 10, 6, 5), torch.randn(2, 10, 6, 3))
    assert out.shape == (2, 10, 7)


def test_deformable_conv_shapes_and_scores_depend_on_features():
    conv = DeformableConv(4, 6, kernel_size=3)
    nf = torch.randn(2, 9, 5, 4)
    a = conv(nf, torch.randn(2, 9, 4))
    b = conv(nf, torch.randn(2, 9, 4))
    assert a.shape == (2, 9, 6)
    assert not torch.allclose(a, b)  # the centre feature changes the kernel scores


def test_hybrid_conv_gate_starts_at_half():
    h = HybridConv(4, 4, 3)
    assert float(torch.sigmoid(h.gate)) == 0.5


def test_local_self_attention_is_residual():
    lsa = LocalSelfAttention(6)
    torch.nn.init.zeros_(lsa.proj.weight)
    torch.nn.init.zeros_(lsa.proj.bias)
    x = torch.randn(2, 8, 6)
    idx = torch.randint(0, 8, (2, 8, 4))
    assert torch.allclose(lsa(x, idx), x)


def test_encoder_output_shapes(tiny):
    enc = FKAConvLSADCEncoder(tiny)
    pts, graph, _, _ = make_inputs(tiny, b=2, n=256)
    out = enc(pts, graph)
    m = tiny.level_sizes(256)[-1]
    assert out.points.shape == (2, m, 3)
    assert out.features.shape == (2, m, tiny.latent_dim)


def test_encoder_is_invariant_to_input_point_order(tiny):
    torch.manual_seed(0)
    enc = FKAConvLSADCEncoder(tiny).eval()
    p = sphere_points(256, 5)
    perm = np.random.default_rng(1).permutation(256)

    def encode(points):
        g, _ = build_encoder_graph(points, tiny)
        out = enc(torch.from_numpy(points)[None], collate_graphs([g]))
        # compare as a set of (position, feature) rows, sorted by position
        rows = torch.cat([out.points[0], out.features[0]], dim=1)
        order = np.lexsort(out.points[0].numpy().T[::-1])
        return rows[torch.from_numpy(order)]

    with torch.no_grad():
        a, b = encode(p), encode(p[perm])
    assert torch.allclose(a, b, atol=1e-5)


def test_encoder_no_dc_removes_deformable_parameters(tiny):
    full = FKAConvLSADCEncoder(tiny)
    ablated = FKAConvLSADCEncoder(replace(tiny, no_dc=True))
    full_names = {n for n, _ in full.named_parameters()}
    ab_names = {n for n, _ in ablated.named_parameters()}
    removed = full_names - ab_names
    assert ab_names < full_names
    assert removed and all(".conv.dc." in n or n.endswith(".conv.gate") for n in removed)
    assert sum(n.endswith(".conv.gate") for n in removed) == 5


def test_encoder_no_lsa_removes_attention_parameters(tiny):
    full = {n for n, _ in FKAConvLSADCEncoder(tiny).named_parameters()}
    ab = {n for n, _ in FKAConvLSADCEncoder(replace(tiny, no_lsa=True)).named_parameters()}
    removed = full - ab
    assert ab < full and removed and all(".lsa." in n for n in removed)
