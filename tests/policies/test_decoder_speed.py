"""The decoder's fast path (its first transposed convolution as a matrix product, its last as a sub-pixel
convolution) computes what the plain stack of transposed convolutions computes: the same images and the same
gradients, to float tolerance. Speed is measured by benchmarks/bench_train.py --before, not here."""

import pytest
import torch
from torch import nn

from clothflat.policies.planet_clothpick.rssm import ConvDecoder, conv_transpose_subpixel


def _plain(decoder: ConvDecoder, feats: torch.Tensor) -> torch.Tensor:
    """The decoder as the plain stack of its layers, one transposed convolution after another."""
    return decoder.deconvs(decoder.fc(feats).view(-1, decoder.embedding, 1, 1))


@pytest.mark.parametrize("channels, depth, embedding", [(1, 16, 512), (3, 16, 512), (3, 32, 1024)])
def test_fast_decoder_matches_the_plain_stack_with_its_gradients(channels, depth, embedding):
    torch.manual_seed(0)
    decoder = ConvDecoder(230, channels, depth, embedding)
    feats = torch.randn(5, 230, requires_grad=True)
    fast, plain = decoder(feats), _plain(decoder, feats)
    assert fast.shape == plain.shape == (5, channels, 64, 64)
    assert torch.allclose(fast, plain, atol=1e-6)
    weights = torch.randn_like(plain)  # a loss that reaches every output pixel differently
    inputs = [feats, *decoder.parameters()]
    fast_grads = torch.autograd.grad((fast * weights).sum(), inputs)
    plain_grads = torch.autograd.grad((plain * weights).sum(), inputs)
    for a, b in zip(fast_grads, plain_grads, strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


@pytest.mark.parametrize("size, stride, height", [(6, 2, 30), (5, 2, 13), (4, 2, 7), (3, 3, 5), (2, 2, 1)])
def test_subpixel_matches_conv_transpose_for_odd_and_even_kernels(size, stride, height):
    torch.manual_seed(1)
    layer = nn.ConvTranspose2d(4, 3, size, stride)
    x = torch.randn(2, 4, height, height + 1)
    expected = layer(x)
    assert expected.shape[-2:] == ((height - 1) * stride + size, height * stride + size)
    assert torch.allclose(conv_transpose_subpixel(x, layer), expected, atol=1e-6)


@pytest.mark.parametrize("layer", [nn.ConvTranspose2d(4, 3, 4, 2, padding=1), nn.ConvTranspose2d(4, 3, (4, 3), 2),
                                   nn.ConvTranspose2d(4, 4, 4, 2, groups=2)])
def test_subpixel_refuses_layers_it_does_not_compute(layer):
    with pytest.raises(ValueError, match="not square, or has padding"):
        conv_transpose_subpixel(torch.zeros(1, 4, 5, 5), layer)
