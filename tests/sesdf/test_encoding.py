import math

import torch

from sesdf.model.encoding import distance_encoding, encoding_dims


def test_distance_encoding_exact_values():
    d = torch.tensor([0.0, 0.25, -0.1], dtype=torch.float64)
    out = distance_encoding(d, levels=5)
    assert out.shape == (3, 13) and encoding_dims(5) == 13
    for row, x in zip(out, d.tolist(), strict=True):
        expected = [x]
        for k in range(6):
            expected += [math.sin(2**k * math.pi * x), math.cos(2**k * math.pi * x)]
        assert torch.allclose(row, torch.tensor(expected, dtype=torch.float64), atol=1e-12)
    # hand-checked entries at d = 0.25: sin(pi/4), cos(pi/4), sin(pi/2), cos(pi/2), sin(pi) ...
    r = out[1]
    assert abs(r[1] - math.sqrt(0.5)) < 1e-12 and abs(r[2] - math.sqrt(0.5)) < 1e-12
    assert abs(r[3] - 1.0) < 1e-12 and abs(r[4]) < 1e-12
    assert abs(r[5]) < 1e-12 and abs(r[6] + 1.0) < 1e-12
    assert out[0].tolist() == [0.0] + [0.0, 1.0] * 6


def test_distance_encoding_ablation_and_batch_shape():
    d = torch.randn(2, 5, 7)
    assert distance_encoding(d, 5, enabled=False).shape == (2, 5, 7, 1)
    assert torch.equal(distance_encoding(d, 5, enabled=False)[..., 0], d)
    assert distance_encoding(d, 3).shape == (2, 5, 7, 9)
