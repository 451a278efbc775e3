import math

import torch

from sesdf.config import LossConfig
from sesdf.losses import sesdf_losses, split_prediction
from sesdf.model import Prediction


def test_each_loss_against_hand_computed_values():
    cfg = LossConfig(lambda_s=2.0, lambda_o=3.0, lambda_r=0.5, lambda_d=10.0, lambda_n=0.1)
    # G_s: two points; d = 0.01 and -0.03; n vs n_gt differ by (0, 0, 0) and (0.3, 0.4, 0) -> norms 0, 0.5
    surface = Prediction(
        occupancy_logits=torch.zeros(1, 2),
        sdf=torch.tensor([[0.01, -0.03]]),
        normals=torch.tensor([[[0.0, 0.0, 1.0], [0.3, 0.4, 1.0]]]),
    )
    n_gt = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])
    # G_o: logits 0 (p = 0.5) with label 1, logit ln 3 (p = 0.75) with label 0; normals of length 1 and 2
    occupancy = Prediction(
        occupancy_logits=torch.tensor([[0.0, math.log(3.0)]]),
        sdf=torch.zeros(1, 2),
        normals=torch.tensor([[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]]),
    )
    labels = torch.tensor([[1.0, 0.0]])
    t = sesdf_losses(surface, occupancy, n_gt, labels, cfg)
    l_s = (10 * 0.01 + 0.1 * 0.0 + 10 * 0.03 + 0.1 * 0.5) / 2  # = 0.225
    l_o = (-math.log(0.5) - math.log(0.25)) / 2
    l_r = (0.0 + 1.0) / 2
    assert abs(float(t["L_s"]) - l_s) < 1e-6
    assert abs(float(t["L_o"]) - l_o) < 1e-6
    assert abs(float(t["L_r"]) - l_r) < 1e-6
    assert abs(float(t["total"]) - (2 * l_s + 3 * l_o + 0.5 * l_r)) < 1e-5
    assert abs(float(t["d_abs"]) - 0.02) < 1e-7 and abs(float(t["n_err"]) - 0.25) < 1e-7


def test_without_sesdf_only_occupancy_trains_and_split():
    pred = Prediction(torch.tensor([[0.0, 0.0, 2.0]]), None, None)
    s, o = split_prediction(pred, 1)
    assert s.occupancy_logits.shape == (1, 1) and o.occupancy_logits.shape == (1, 2)
    t = sesdf_losses(s, o, torch.zeros(1, 1, 3), torch.tensor([[1.0, 1.0]]), LossConfig())
    assert float(t["L_s"]) == 0 and float(t["L_r"]) == 0
    expected = (math.log(2.0) + math.log(1 + math.exp(-2.0))) / 2
    assert abs(float(t["total"]) - expected) < 1e-6
