"""The objectives of AquaBEV-Nav (paper, "Planner Aware Spatial Objectives"), each as the paper defines it.

Shapes: BEV tensors (B, rows, cols); polar tensors (B, R, A) with R range bins (near→far) and A azimuth
rays (left→right). Probabilities p are sigmoid(logits). Where the paper leaves a choice open we note
our reading next to it (docs/perception.md collects them).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

EPS = 1e-6


def masked_bce(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, pos_weight: float = 1.0) -> torch.Tensor:
    """Task loss of one field: BCE over the cells the mask keeps (observability masking)."""
    pw = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    per = F.binary_cross_entropy_with_logits(logits, target, reduction="none", pos_weight=pw)
    return (per * mask).sum() / mask.sum().clamp_min(1.0)


def anchor(z_occ: torch.Tensor, z_occ_frozen: torch.Tensor) -> torch.Tensor:
    """L_anchor = ||z_occ − z_occ^frozen||²; our reading: the mean over cells (the norm scaled by 1/N),
    so that λa = 1 weighs it like the other per-cell terms."""
    return ((z_occ - z_occ_frozen.detach()) ** 2).mean()


def anchor_unlabelled(bev: torch.Tensor, bev_frozen: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
    """L_anchor for a set without target labels and with structure labels only where it observed (the sonar's):
    the occupancy (channel 0) and the target (2) held everywhere, the structure (1) where `observed` is 0; each
    the mean over all cells, as `anchor`. bev, bev_frozen: (B, 4, H, W) logits; observed: (B, H, W) 0/1."""
    f = bev_frozen.detach()
    hidden = 1.0 - observed
    return (anchor(bev[:, 0], f[:, 0]) + anchor(bev[:, 2], f[:, 2])
            + (((bev[:, 1] - f[:, 1]) ** 2) * hidden).mean())


def emd_1d(p: torch.Tensor, q: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Σ_k |Σ_{j≤k} p̃_j − Σ_{j≤k} q̃_j| along dim, with p̃, q̃ = p, q normalised by (sum + ε). In bins."""
    pn = p / (p.sum(dim=dim, keepdim=True) + EPS)
    qn = q / (q.sum(dim=dim, keepdim=True) + EPS)
    return (torch.cumsum(pn, dim=dim) - torch.cumsum(qn, dim=dim)).abs().sum(dim=dim)


def radial(p: torch.Tensor, q: torch.Tensor, dr_m: float, valid: torch.Tensor | None = None) -> torch.Tensor:
    """L_rad: mean over valid rays Θ+ of Δr · EMD along range of the normalised structure mass.

    p, q: (B, R, A) predicted and true structure mass. Θ+ = rays with true structure (and `valid`, if given).
    """
    emd = emd_1d(p, q, dim=1)  # (B, A)
    ok = q.sum(dim=1) > 0
    if valid is not None:
        ok = ok & valid
    n = ok.sum()
    if n == 0:
        return p.sum() * 0.0
    return dr_m * (emd * ok).sum() / n


def spatial_fp(
    p: torch.Tensor,
    y: torch.Tensor,
    dist_cells: torch.Tensor,
    d_max_cells: float,
    cell_m: float,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_sfp = δ · Σ p(1−y) min(D, D_max) / (Σ p(1−y) + ε), per frame, averaged over the batch.

    dist_cells: (B, rows, cols) distance of each cell from the nearest true target cell, in cells (a frame
    with no target has D = D_max everywhere). mask: our reading restricts the sums to observed cells.
    """
    fp = p * (1 - y)
    if mask is not None:
        fp = fp * mask
    w = dist_cells.clamp(max=d_max_cells)
    num = (fp * w).flatten(1).sum(1)
    den = fp.flatten(1).sum(1) + EPS
    return (cell_m * num / den).mean()


def target_transport(
    p: torch.Tensor,
    q: torch.Tensor,
    dr_m: float,
    dtheta_rad: float,
    ref_range_m: float = 5.0,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_tgt: EMD of the normalised target distribution along range (m) plus along azimuth (rad, in metres
    at the reference range). Our reading: the distributions are the frame's target mass marginals over range
    and over azimuth; frames without a true target are skipped. p, q: polar (B, R, A)."""
    if mask is not None:
        p = p * mask
        q = q * mask
    has = q.flatten(1).sum(1) > 0
    if has.sum() == 0:
        return p.sum() * 0.0
    er = emd_1d(p.sum(dim=2), q.sum(dim=2), dim=1) * dr_m
    ea = emd_1d(p.sum(dim=1), q.sum(dim=1), dim=1) * dtheta_rad * ref_range_m
    return ((er + ea) * has).sum() / has.sum()


def distill_weights(range_centers_m: torch.Tensor) -> torch.Tensor:
    """(1 + r/5) per range bin."""
    return 1.0 + range_centers_m / 5.0


def distill(z_student: torch.Tensor, z_teacher: torch.Tensor, range_centers_m: torch.Tensor) -> torch.Tensor:
    """L_distill = (1/N) Σ_{θ,r} (1 + r/5) (z^s − z^t)²; polar structure logits (B, R, A)."""
    w = distill_weights(range_centers_m).view(1, -1, 1)
    return (w * (z_student - z_teacher.detach()) ** 2).mean()


def range_ce(range_logits: torch.Tensor, first_hit: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Auxiliary range classification: per ray, the bin of the first occupied cell (R = none).
    range_logits (B, R+1, A), first_hit (B, A) long, valid (B, A) bool (rays the camera observed)."""
    per = F.cross_entropy(range_logits, first_hit, reduction="none")
    return (per * valid).sum() / valid.sum().clamp_min(1)
