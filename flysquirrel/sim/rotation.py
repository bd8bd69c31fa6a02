"""Quaternion helpers, batched. Quaternions are scalar-first (w, x, y, z), body -> world.

Euler angles are ZYX (yaw psi, pitch theta, roll phi) of the FRD body in the NED world, so
pitch > 0 is nose up.
"""

from __future__ import annotations

import torch
from torch import Tensor


def quat_mul(q1: Tensor, q2: Tensor) -> Tensor:
    """Hamilton product q1 * q2, (..., 4) x (..., 4) -> (..., 4)."""
    w1, x1, y1, z1 = q1.unbind(-1)
    w2, x2, y2, z2 = q2.unbind(-1)
    return torch.stack(
        (
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ),
        dim=-1,
    )


def quat_conj(q: Tensor) -> Tensor:
    """Conjugate (inverse of a unit quaternion), (..., 4)."""
    return q * q.new_tensor((1.0, -1.0, -1.0, -1.0))


def quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate v by q: v_world = R(q) v_body, (..., 4), (..., 3) -> (..., 3)."""
    w = q[..., :1]
    u = q[..., 1:]
    # v' = v + 2 w (u x v) + 2 u x (u x v)
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def quat_rotate_inverse(q: Tensor, v: Tensor) -> Tensor:
    """Rotate v by q^-1: v_body = R(q)^T v_world."""
    w = q[..., :1]
    u = -q[..., 1:]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def quat_exp(rotvec: Tensor) -> Tensor:
    """Unit quaternion of a rotation vector (axis * angle, rad), (..., 3) -> (..., 4).

    Uses sinc so that a zero rotation is exact and differentiable.
    """
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True)
    half = 0.5 * angle
    # sin(half)/angle = 0.5 * sinc(half/pi) with torch.sinc(x) = sin(pi x)/(pi x)
    scale = 0.5 * torch.sinc(half / torch.pi)
    return torch.cat((torch.cos(half), rotvec * scale), dim=-1)


def quat_integrate(q: Tensor, ang_vel_b: Tensor, dt: float) -> Tensor:
    """q(t + dt) for a constant body rate: q * exp(omega_b dt), renormalized (as MuJoCo)."""
    q_new = quat_mul(q, quat_exp(ang_vel_b * dt))
    return q_new / torch.linalg.vector_norm(q_new, dim=-1, keepdim=True)


def quat_from_euler(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """ZYX Euler angles (rad) -> quaternion, (...) x 3 -> (..., 4)."""
    cr, sr = torch.cos(0.5 * roll), torch.sin(0.5 * roll)
    cp, sp = torch.cos(0.5 * pitch), torch.sin(0.5 * pitch)
    cy, sy = torch.cos(0.5 * yaw), torch.sin(0.5 * yaw)
    return torch.stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        dim=-1,
    )


def euler_from_quat(q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Quaternion -> ZYX Euler angles (roll, pitch, yaw), rad; pitch in [-pi/2, pi/2]."""
    w, x, y, z = q.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_rates(roll: Tensor, pitch: Tensor, ang_vel_b: Tensor) -> Tensor:
    """Body rates (p, q, r) -> ZYX Euler angle rates (roll_dot, pitch_dot, yaw_dot), (..., 3)."""
    p, q, r = ang_vel_b.unbind(-1)
    sr, cr = torch.sin(roll), torch.cos(roll)
    tp, cp = torch.tan(pitch), torch.cos(pitch)
    qs_rc = q * sr + r * cr
    return torch.stack((p + qs_rc * tp, q * cr - r * sr, qs_rc / cp), dim=-1)


def gravity_in_body(q: Tensor) -> Tensor:
    """Unit gravity direction (world +z, NED) in the body frame, (..., 4) -> (..., 3)."""
    w, x, y, z = q.unbind(-1)
    # third row of R^T = third column of R ... R^T e_z
    return torch.stack((2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)), dim=-1)


def quat_canonical(q: Tensor) -> Tensor:
    """Same rotation with w >= 0 (for comparisons)."""
    return torch.where(q[..., :1] < 0, -q, q)
