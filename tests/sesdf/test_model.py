import dataclasses

import pytest
import torch

from sesdf.config import load_config
from sesdf.model import SeSDFNet, count_parameters
from sesdf.model.heads import FusedMLP
from sesdf.model.hourglass import HourglassEncoder
from sesdf.model.volume import (
    BodyVolumeEncoder,
    LocalPoolPointNet,
    UNet3D,
    sample_volume,
    voxel_index,
)
from tests.sesdf.fixtures import sphere_batch, tiny_model_config


def test_hourglass_shapes_per_stack():
    enc = HourglassEncoder(stacks=2, depth=2, channels=16, out_features=8)
    out = enc(torch.randn(2, 3, 64, 64))
    assert len(out) == 2 and all(o.shape == (2, 8, 16, 16) for o in out)


def test_pointnet_volume_unet_shapes():
    pn = LocalPoolPointNet(hidden=8, blocks=3, out_channels=6, res=8)
    vol = pn(torch.rand(2, 100, 3) * 2 - 1)
    assert vol.shape == (2, 6, 8, 8, 8)
    unet = UNet3D(6, 5, base=4, levels=3)
    assert unet(vol).shape == (2, 5, 8, 8, 8)
    body = BodyVolumeEncoder(8, 2, 6, 8, 4, 2, 7, padding=0.2)
    v, centre, half = body(torch.randn(3, 50, 3))
    assert v.shape == (3, 7, 8, 8, 8) and centre.shape == (3, 3) and half.shape == (3,)


def test_voxel_layout_matches_trilinear_sampling():
    # A feature pooled into the voxel of a point is read back by grid_sample at that voxel's centre.
    res = 4
    pts = torch.tensor([[[0.6, -0.3, 0.1], [-0.9, 0.8, -0.55]]])
    idx = voxel_index(pts, res)
    vol = torch.zeros(1, 1, res**3)
    vol[0, 0, idx[0, 0]] = 1.0
    vol[0, 0, idx[0, 1]] = 2.0
    vol = vol.reshape(1, 1, res, res, res)
    centres = (((pts + 1) * 0.5 * res).floor() + 0.5) / res * 2 - 1
    got = sample_volume(vol, centres)[0, :, 0]
    assert torch.allclose(got, torch.tensor([1.0, 2.0]))
    assert sample_volume(vol, torch.tensor([[[3.0, 0.0, 0.0]]])).abs().max() == 0  # outside the cube: zero


def test_fused_mlp_single_view_is_plain_mlp_and_fusion_mixes_views():
    torch.manual_seed(0)
    mlp = FusedMLP(5, (8, 6, 4), 2)
    x = torch.randn(2, 1, 7, 5)
    out = mlp(x, torch.ones(2, 1, 7))
    assert out.shape == (2, 7, 2)
    # two identical views fused with any weights give the single-view answer
    w = torch.rand(2, 2, 7)
    w = w / w.sum(1, keepdim=True)
    assert torch.allclose(mlp(x.repeat(1, 2, 1, 1), w), out, atol=1e-6)
    # a weight of 1 on view 0 ignores view 1 entirely
    x2 = torch.cat([x, torch.randn_like(x)], dim=1)
    one_hot = torch.stack([torch.ones(2, 7), torch.zeros(2, 7)], dim=1)
    assert torch.allclose(mlp(x2, one_hot), out, atol=1e-6)


@pytest.mark.parametrize("views", [1, 3])
@pytest.mark.parametrize(
    "ablation",
    [
        {},
        {"use_sesdf": False},
        {"distance_encoding": False},
        {"use_3d": False},
        {"intermediate_supervision": True},
        {"sdf_normals": "gradient"},
        {"sdf_residual": False},
        {"sdf_residual": False, "sdf_normals": "gradient"},
    ],
)
def test_network_output_shapes_and_ablations(views, ablation):
    cfg = tiny_model_config(**ablation, hg_stacks=2)
    model = SeSDFNet(cfg.model)
    b = sphere_batch(batch=2, views=views, n_s=16, n_o=24)
    enc = model.encode(b.images, b.body_vertices)
    assert len(enc.features_2d) == 2 and enc.features_2d[-1].shape == (2 * views, 16, 16, 16)
    pred = model.query(enc, b.points, b.calib, b.body_sdf, b.body_normals, b.gaps)
    assert pred.occupancy_logits.shape == (2, 40)
    assert ((pred.occupancy >= 0) & (pred.occupancy <= 1)).all()
    has_sdf = cfg.model.use_3d and cfg.model.use_sesdf
    assert (pred.sdf is not None) == has_sdf and (pred.normals is not None) == has_sdf
    if has_sdf:
        assert pred.sdf.shape == (2, 40) and pred.normals.shape == (2, 40, 3)
        (pred.sdf.sum() + pred.occupancy_logits.sum()).backward()
        assert model.sdf_head.out.weight.grad.abs().sum() > 0
        # Both heads' output layers start at zero (residual SDF, occupancy prior): the encoders get their
        # gradient from the second step on, once one step has moved those layers.
        with torch.no_grad():
            for p in model.parameters():
                if p.grad is not None:
                    p -= 0.1 * p.grad
        model.zero_grad()
        pred = model.query(model.encode(b.images, b.body_vertices), b.points, b.calib, b.body_sdf, b.body_normals,
                           b.gaps)  # fmt: skip
        (pred.sdf.sum() + pred.occupancy_logits.sum()).backward()
        assert model.body_encoder.pointnet.fc_pos.weight.grad.abs().sum() > 0
        assert model.image_encoder.conv1.weight.grad.abs().sum() > 0
    if not cfg.model.use_3d:
        assert model.body_encoder is None and model.sdf_head is None


def test_residual_sesdf_starts_at_body_sdf():
    # The residual's output layer starts at zero, so f_sd returns exactly the body SDF/normal at first.
    model = SeSDFNet(tiny_model_config().model)
    b = sphere_batch(batch=1, n_s=8, n_o=8)
    pred = model.query(model.encode(b.images, b.body_vertices), b.points, b.calib, b.body_sdf, b.body_normals)
    assert torch.allclose(pred.sdf, b.body_sdf) and torch.allclose(pred.normals, b.body_normals)


@pytest.mark.parametrize("residual", [True, False])
def test_gradient_normals_start_at_the_body_and_are_the_gradient_of_d(residual):
    # sdf_normals = gradient: n is d's tetrahedral difference. Untrained (residual output 0) it is exactly n';
    # with a trained-looking head it matches autograd's gradient of d (d' moving with the point as d' + dx . n'),
    # in the residual and in the direct form.
    cfg = tiny_model_config(sdf_normals="gradient", sdf_residual=residual)
    b = sphere_batch(batch=1, n_s=32, n_o=32)
    model = SeSDFNet(cfg.model)
    assert model.sdf_head.out.out_features == 1
    pred = model.query(model.encode(b.images, b.body_vertices), b.points, b.calib, b.body_sdf, b.body_normals)
    if residual:
        assert torch.allclose(pred.sdf, b.body_sdf, atol=1e-6)
        assert torch.allclose(pred.normals, b.body_normals, atol=1e-4)
    else:  # the direct form starts wherever its random output layer puts d, not at the body
        assert not torch.allclose(pred.sdf, b.body_sdf, atol=1e-3)

    torch.manual_seed(0)
    model = SeSDFNet(dataclasses.replace(cfg.model, gradient_step_m=1e-6)).double()
    with torch.no_grad():
        model.sdf_head.out.weight.normal_(0.0, 0.02)
    enc = model.encode(b.images.double(), b.body_vertices.double())
    points = b.points.double().requires_grad_(True)
    normals = b.body_normals.double()
    moving_body_sdf = b.body_sdf.double() + ((points - points.detach()) * normals).sum(-1)
    pred = model.query(enc, points, b.calib.double(), moving_body_sdf, normals)
    (grad,) = torch.autograd.grad(pred.sdf.sum(), points)
    assert (grad - b.body_normals.double()).norm(dim=-1).median() > 0.05  # the head does change the gradient
    close = (pred.normals - grad).norm(dim=-1) < 1e-3 * grad.norm(dim=-1).clamp_min(1.0)
    assert close.float().mean() > 0.9  # all but points whose stencil straddles a ReLU kink or a feature cell edge


@pytest.mark.parametrize("ablation", [{}, {"use_sesdf": False}, {"distance_encoding": False}])
def test_occupancy_prior_starts_at_the_body(ablation):
    # With the prior (every preset's), an untrained model's logits are exactly -d'/tau: the body fit's
    # inside/outside; without it (the dataclass default, older checkpoints) they are not.
    cfg = tiny_model_config(**ablation)
    assert cfg.model.occupancy_prior_m == 0.01
    b = sphere_batch(batch=1, n_s=8, n_o=32)
    model = SeSDFNet(cfg.model)
    pred = model.query(model.encode(b.images, b.body_vertices), b.points, b.calib, b.body_sdf, b.body_normals)
    assert torch.allclose(pred.occupancy_logits, -b.body_sdf / 0.01, atol=1e-5)
    assert ((pred.occupancy > 0.5) == (b.body_sdf < 0)).all()
    off = SeSDFNet(dataclasses.replace(cfg.model, occupancy_prior_m=0.0))
    logits = off.query(off.encode(b.images, b.body_vertices), b.points, b.calib, b.body_sdf, b.body_normals)
    assert not torch.allclose(logits.occupancy_logits, -b.body_sdf / 0.01, atol=1e-2)


def test_preset_parameter_counts():
    counts = {p: count_parameters(SeSDFNet(load_config(p).model)) for p in ("tiny", "light", "paper")}
    assert counts["tiny"] < 100_000 < counts["light"] < 2_000_000 < counts["paper"]
    # the paper preset follows the SeSDF code's widths: 4 hourglass stacks of 256 (about 21.5M in all)
    assert 20e6 < counts["paper"] < 23e6
    three = dataclasses.replace(load_config("paper").model, hg_stacks=3)
    assert 17e6 < count_parameters(SeSDFNet(three)) < 19e6
