"""Batched rotation math on torch tensors. Quaternions are w, x, y, z (MuJoCo's order).

All functions broadcast over leading dimensions and never branch on tensor values.
"""

from __future__ import annotations

import torch


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """Conjugate (inverse of a unit quaternion), (..., 4)."""
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def _hamilton_tensor() -> torch.Tensor:
    """C with (a * b)_i = sum_jk C[j, i, k] a_j b_k, shape (4, 4, 4)."""
    c = torch.zeros(4, 4, 4, dtype=torch.float64)
    # Rows: w, x, y, z of the product; (j, k, sign) per term of the Hamilton product.
    terms = {
        0: ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
        1: ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
        2: ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
        3: ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)),
    }
    for i, row in terms.items():
        for j, k, sign in row:
            c[j, i, k] = sign
    return c


_HAMILTON = _hamilton_tensor()


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b, (..., 4) (as one contraction: few ops on small batches)."""
    c = _HAMILTON.to(a.device, a.dtype)
    left = torch.tensordot(a, c, dims=([-1], [0]))  # (..., 4, 4), the matrix of a *
    return (left @ b.unsqueeze(-1)).squeeze(-1)


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_apply_inv(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by the inverse of unit quaternions q (..., 4)."""
    return quat_apply(quat_conj(q), v)


def _levi_civita() -> torch.Tensor:
    eps = torch.zeros(3, 3, 3, dtype=torch.float64)
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[a, b, c], eps[a, c, b] = 1.0, -1.0
    return eps


_NEG_LEVI_CIVITA = -_levi_civita()


def quat_to_mat(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4); columns are local axes.

    R = (w^2 - v.v) I + 2 v v^T + 2 w [v]x, written as a handful of batched ops.
    """
    w, v = q[..., :1, None], q[..., 1:]
    eye = torch.eye(3, dtype=q.dtype, device=q.device)
    skew = torch.einsum("ijk,...k->...ij", _NEG_LEVI_CIVITA.to(q.device, q.dtype), v)
    vv = v.unsqueeze(-1) * v.unsqueeze(-2)
    return (w.square() - v.square().sum(-1)[..., None, None]) * eye + 2.0 * (vv + w * skew)


def rot6d(q: torch.Tensor) -> torch.Tensor:
    """First two columns of the rotation matrix, row-major as BeyondMimic, (..., 6)."""
    return quat_to_mat(q)[..., :2].reshape(*q.shape[:-1], 6)


def quat_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle in [0, pi] of unit quaternions (..., 4) -> (...)."""
    return 2.0 * torch.atan2(torch.linalg.norm(q[..., 1:], dim=-1), q[..., 0].abs())


def quat_error_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle of the rotation between a and b, (..., 4) -> (...)."""
    return quat_angle(quat_mul(quat_conj(a), b))


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    """Quaternion of a rotation by `yaw` (...) about world z -> (..., 4)."""
    h = 0.5 * yaw
    z = torch.zeros_like(h)
    return torch.stack([torch.cos(h), z, z, torch.sin(h)], dim=-1)


def quat_from_rotvec(v: torch.Tensor) -> torch.Tensor:
    """Quaternion of rotation vectors (..., 3)."""
    angle = torch.linalg.norm(v, dim=-1, keepdim=True)
    axis = v / angle.clamp_min(1e-12)
    return torch.cat([torch.cos(0.5 * angle), axis * torch.sin(0.5 * angle)], dim=-1)


def down_in_frame(q: torch.Tensor) -> torch.Tensor:
    """World down direction (0, 0, -1) expressed in frames q (..., 4) -> (..., 3).

    That is minus the last row of the rotation matrix, in closed form.
    """
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [2.0 * (w * y - x * z), -2.0 * (y * z + w * x), 2.0 * (x * x + y * y) - 1.0], dim=-1
    )


def body_velocity_w(
    xpos: torch.Tensor, cvel: torch.Tensor, root_com: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear velocity of body origins and angular velocity, world frame.

    Args:
        xpos: Body origins (..., B, 3).
        cvel: MuJoCo com-based velocities (angular, linear) (..., B, 6).
        root_com: Subtree centre of mass of the bodies' tree root (..., 1 or B, 3).

    Returns:
        Linear (..., B, 3) and angular (..., B, 3) velocity.
    """
    ang, lin = cvel[..., :3], cvel[..., 3:]
    return lin + torch.cross(ang, xpos - root_com, dim=-1), ang


def mat_apply_inv(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R^T v for rotation matrices (..., 3, 3) and vectors (..., 3)."""
    return (v.unsqueeze(-2) @ m).squeeze(-2)


def mat_relative(m_a: torch.Tensor, m_b: torch.Tensor) -> torch.Tensor:
    """R_a^T R_b: orientation b in frame a, (..., 3, 3)."""
    return m_a.transpose(-1, -2) @ m_b


def mat_angle(m: torch.Tensor) -> torch.Tensor:
    """Rotation angle in [0, pi] of rotation matrices (..., 3, 3) -> (...).

    atan2(sin, cos) with sin from the skew part: exact near zero, unlike acos of the trace.
    """
    cos = 0.5 * (m.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)
    skew = torch.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
    )
    return torch.atan2(0.5 * torch.linalg.norm(skew, dim=-1), cos)


def mat_rot6d(m: torch.Tensor) -> torch.Tensor:
    """First two columns row-major (BeyondMimic's 6-D layout) of matrices (..., 3, 3)."""
    return m[..., :2].reshape(*m.shape[:-2], 6)


def mat_down(m: torch.Tensor) -> torch.Tensor:
    """World down (0, 0, -1) in frames with rotation matrices (..., 3, 3) -> (..., 3)."""
    return -m[..., 2, :]
