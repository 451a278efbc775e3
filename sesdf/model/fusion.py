"""Multi-view fusion weights (paper Sec. 3.3 and its supplement), normalised over views per point.

- occlusion (the paper's): w_i = 1 / |Z_i(X) - Z_i(X_i')|, X_i' the body surface that view i sees on X's
  ray (sesdf/occlusion.py). The gap is clamped below at `eps`: a point on the visible body surface or in
  front of the body (a miss: not occluded) gets the largest weight 1 / eps instead of 1 / 0.
- mean: average pooling (PIFu's multi-view).
- visibility: 1 where view i is not occluded by the body (gap <= eps), else 0; all views where none is.
- normal: tanh(arccos(cos a_i)), a_i the angle between the body normal n'(X) and view i's viewing
  direction, so a body surface facing the camera (cos = -1) gets tanh(pi) and one facing away gets 0.
"""

from __future__ import annotations

import torch


def fusion_weights(
    kind: str,
    views: int,
    gaps: torch.Tensor | None,
    body_normals: torch.Tensor | None,
    view_dirs: torch.Tensor,
    eps: float,
) -> torch.Tensor:
    """(B, V, N) weights summing to 1 over V. gaps (B, V, N) metres; body_normals (B, N, 3); view_dirs (B, V, 3)."""
    if views == 1 or kind == "mean":
        ref = gaps if gaps is not None else body_normals[..., 0][:, None]
        b, n = ref.shape[0], ref.shape[-1]
        return view_dirs.new_full((b, views, n), 1.0 / views)
    if kind in ("occlusion", "visibility"):
        if gaps is None:
            raise ValueError(f"'{kind}' fusion of {views} views needs the per-view occlusion gaps")
        if kind == "occlusion":
            w = 1.0 / gaps.clamp_min(eps)
        else:
            w = (gaps <= eps).to(gaps.dtype)
            w = torch.where(w.sum(dim=1, keepdim=True) > 0, w, torch.ones_like(w))
    elif kind == "normal":
        if body_normals is None:
            raise ValueError("'normal' fusion needs the body normals")
        cos = torch.einsum("bvc,bnc->bvn", view_dirs, body_normals).clamp(-1.0, 1.0)
        w = torch.tanh(torch.arccos(cos)).clamp_min(1e-6)
    else:
        raise ValueError(f"unknown fusion '{kind}'")
    return w / w.sum(dim=1, keepdim=True)
