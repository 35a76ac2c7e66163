"""The safe-set head's mathematics: the exact projection onto a predicted polygon, and the set loss (pure torch).

The head predicts K half-planes n_k . z >= c_k in *normalised* action units
z = (u - u_mid) / u_half (the static box [a_min, a_max] x [-omega_max, omega_max] is [-1, 1]^2), with
unit normals n_k, so n_k . z - c_k is the signed distance of z to the k-th edge, in normalised units.
In physical units (a m/s^2, omega rad/s) the same half-plane is G_k u >= b_k with G_k = n_k / u_half
and b_k = c_k + G_k . u_mid (``physical_rows``).

``project`` is the deployed filter: u_safe = argmin ||u - u_nom||^2 (physical units, the teacher's
objective) over the half-planes intersected with the realisable box, in closed form:

1. inside: u_nom satisfies every row -> u_nom itself, bit for bit;
2. one edge: otherwise the optimum lies on the boundary, at the projection of u_nom onto one row's
   line or
3. one vertex: at the crossing of two rows' lines; of all these candidates that satisfy every row,
   the nearest to u_nom is the optimum (the true optimum is among them and is feasible, and no feasible
   point is nearer);
4. empty set: no candidate is feasible -> the fallback, full braking at the box's lowest a with the
   yaw rate the head predicts (clipped to the box).

The rows are the K half-planes and the box's four edges, so there are K + 4 edge projections and
(K + 4)(K + 3) / 2 vertices: all computed at once with standard ONNX ops (MatMul, Div, Where, ArgMin,
GatherElements), no loop, no solver.

``set_loss`` is the dense supervision of the half-planes: at grid points of the action box the logit
of "admissible" is a smooth minimum of the K margins, -logsumexp_k(-(n_k . z - c_k) / tau) (tau =
``SET_TEMPERATURE`` normalised units), scored by binary cross-entropy against the teacher's label.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

SET_TEMPERATURE = 0.05
"""tau, normalised action units: the smooth minimum -tau logsumexp(-m / tau) is within tau log K of the
hard minimum of the K margins m (K = 4: 0.07, below the 0.1 spacing of a 21-point grid over [-1, 1]), and the
admissibility logit is that smooth minimum over tau: a point one grid step inside scores logit ~2 (p 0.88)."""
_TOL_EPS = 64.0
"""A row holds when G u - b >= -_TOL_EPS eps(dtype) (1 + |b| + |G_a u_a| + |G_omega u_omega|): rounding of the candidates' own arithmetic."""


def box_rows(u_lo: torch.Tensor, u_hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The box u_lo <= u <= u_hi, (..., 2) corners, as four rows G u >= b: (..., 4, 2) and (..., 4)."""
    one = torch.ones_like(u_lo[..., :1])
    zero = torch.zeros_like(one)
    G = torch.stack(
        [torch.cat([one, zero], -1), torch.cat([-one, zero], -1), torch.cat([zero, one], -1), torch.cat([zero, -one], -1)], dim=-2
    )
    b = torch.stack([u_lo[..., 0], -u_hi[..., 0], u_lo[..., 1], -u_hi[..., 1]], dim=-1)
    return G, b


def physical_rows(normal: torch.Tensor, offset: torch.Tensor, u_mid: torch.Tensor, u_half: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Half-planes n . z >= c in normalised units ((..., K, 2) unit normals, (..., K) offsets) as rows G u >= b in physical units."""
    G = normal / u_half
    return G, offset + (G * u_mid).sum(-1)


def _holds(G: torch.Tensor, b: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(..., Q) bool: candidates u (..., Q, 2) satisfy every row G (..., M, 2), b (..., M), to rounding."""
    terms = G[..., None, :, :] * u[..., :, None, :]  # (..., Q, M, 2)
    slack = terms.sum(-1) - b[..., None, :]
    tol = _TOL_EPS * torch.finfo(u.dtype).eps * (1.0 + b.abs()[..., None, :] + terms.abs().sum(-1))
    return (slack >= -tol).all(-1)


def _pairs(m: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    i, j = torch.triu_indices(m, m, offset=1, device=device)
    return i, j


def project(
    u_nom: torch.Tensor, G: torch.Tensor, b: torch.Tensor, u_lo: torch.Tensor, u_hi: torch.Tensor, omega_fallback: torch.Tensor
) -> torch.Tensor:
    """argmin ||u - u_nom||^2 s.t. G u >= b and u_lo <= u <= u_hi, exactly; the fallback where that set is empty.

    Args:
        u_nom: (..., 2) commands (a m/s^2, omega rad/s).
        G: (..., K, 2), b: (..., K) the half-planes in physical units (``physical_rows``); K may be 0.
        u_lo, u_hi: (..., 2) the realisable box's corners (``StudentNet.action_box``).
        omega_fallback: (..., 1) yaw rate of the fallback, rad/s (clipped to the box).
    Returns:
        (..., 2) u_safe; u_nom itself where it satisfies every row.
    """
    Gb, bb = box_rows(u_lo, u_hi)
    G = torch.cat([G, Gb], dim=-2)
    b = torch.cat([b, bb], dim=-1)
    # 1. inside
    inside = _holds(G, b, u_nom[..., None, :])[..., 0]
    # 2. one edge: u_nom moved onto each row's line G_i u = b_i
    norm2 = (G * G).sum(-1)
    live = norm2 > 0.0
    step = (b - (G * u_nom[..., None, :]).sum(-1)) / torch.where(live, norm2, torch.ones_like(norm2))
    edge = u_nom[..., None, :] + step[..., None] * G
    # 3. one vertex: the crossing of the lines of rows i < j (Cramer's rule)
    i, j = _pairs(G.shape[-2], G.device)
    Gi, Gj, bi, bj = G[..., i, :], G[..., j, :], b[..., i], b[..., j]
    det = Gi[..., 0] * Gj[..., 1] - Gi[..., 1] * Gj[..., 0]
    crossing = det.abs() > torch.finfo(det.dtype).eps * (Gi.abs().sum(-1) * Gj.abs().sum(-1))
    det = torch.where(crossing, det, torch.ones_like(det))
    vertex = torch.stack([(bi * Gj[..., 1] - bj * Gi[..., 1]) / det, (Gi[..., 0] * bj - Gj[..., 0] * bi) / det], dim=-1)
    candidates = torch.cat([edge, vertex], dim=-2)
    ok = torch.cat([live, crossing], dim=-1) & _holds(G, b, candidates)
    d2 = ((candidates - u_nom[..., None, :]) ** 2).sum(-1)
    d2 = torch.where(ok, d2, torch.full_like(d2, torch.finfo(d2.dtype).max))
    k = torch.argmin(d2, dim=-1, keepdim=True)
    nearest = torch.gather(candidates, -2, k[..., None].expand(*k.shape, 2)).squeeze(-2)
    # 4. empty set: brake fully at the box's lowest a, the predicted yaw rate
    fallback = torch.cat([u_lo[..., :1], torch.minimum(torch.maximum(omega_fallback, u_lo[..., 1:]), u_hi[..., 1:])], dim=-1)
    empty = ~ok.any(-1)
    return torch.where(inside[..., None], u_nom, torch.where(empty[..., None], fallback, nearest))


def admissibility_logit(normal: torch.Tensor, offset: torch.Tensor, z: torch.Tensor, temperature: float = SET_TEMPERATURE) -> torch.Tensor:
    """(..., Q) logit of "z is admissible": -logsumexp_k(-(n_k . z - c_k) / tau).

    Args:
        normal: (..., K, 2) unit normals; offset: (..., K); z: (Q, 2) or (..., Q, 2) points, normalised units.
    """
    margin = (z[..., :, None, :] * normal[..., None, :, :]).sum(-1) - offset[..., None, :]  # (..., Q, K)
    return -torch.logsumexp(-margin / temperature, dim=-1)


def set_loss(
    normal: torch.Tensor, offset: torch.Tensor, z: torch.Tensor, admissible: torch.Tensor, mask: torch.Tensor, temperature: float = SET_TEMPERATURE
) -> torch.Tensor:
    """(B,) per state: mean over its masked grid points of BCE(admissibility logit, teacher label).

    Args:
        normal: (B, K, 2), offset: (B, K) predicted half-planes, normalised units.
        z: (Q, 2) grid points, normalised units. admissible: (B, Q) bool teacher labels (all False for an
        infeasible state). mask: (B, Q) bool, the points that count (inside the state's realisable box:
        outside it the box, not the half-planes, decides). A state without a masked point scores 0.
    """
    logit = admissibility_logit(normal, offset, z, temperature)
    bce = F.binary_cross_entropy_with_logits(logit, admissible.to(logit.dtype), reduction="none")
    w = mask.to(logit.dtype)
    return (bce * w).sum(-1) / w.sum(-1).clamp(min=1.0)
