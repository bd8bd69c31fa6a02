"""The side view every drawing of a flight shares: the oblique projection, the drone's arms and membranes in the
body frame, and what a row of the GIF / MP4 draws per frame. Used by `plots/animation.py` (the report's GIF),
`plots/video.py` (the MP4), `plots/replay.py` (the 3D replay's meshes) and `flysquirrel.gym` (the env's frames).

World (x, y, z) -> screen (x + k y cos 210 deg, -z + k y sin 210 deg), k = 0.5: x forward, altitude h = -z up; the
right wing (y > 0, towards the viewer) sits down-left of the body, the left wing up-right. The membranes are the
polygons of `sim/wing.py` at the given (actual, servo) opening: the folded decagon and the open octagon differ.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from flysquirrel.config import WingGeometry
from flysquirrel.sim.rotation import quat_rotate
from flysquirrel.sim.wing import DECAGON, OCTAGON, is_decagon, polygon_area_centroid, wing_points

OBLIQUE = 0.5 * np.array([math.cos(math.radians(210.0)), math.sin(math.radians(210.0))])
"""Screen offset per metre of world y (towards the viewer)."""
DRONE_FRACTION = 0.08
"""Drawn body length on the track as a fraction of the track's x span (sets the magnification)."""
CLOSE_UP_M = 0.3
"""Half width of the close-up view, m."""


def project(pts_w: np.ndarray) -> np.ndarray:
    """World (..., 3) -> oblique side-view screen (..., 2): (x, h = -z) plus the y offset."""
    return np.stack((pts_w[..., 0], -pts_w[..., 2]), axis=-1) + pts_w[..., 1:2] * OBLIQUE


def body_to_world(pts_b: np.ndarray, quat_wb: np.ndarray, pos_w: np.ndarray, scale: float) -> np.ndarray:
    """Body points (F, P, 3) magnified by scale, rotated by quat_wb (F, 4), moved to pos_w (F, 3)."""
    q = torch.as_tensor(quat_wb, dtype=torch.float64)[:, None, :].expand(-1, pts_b.shape[1], -1)
    rotated = quat_rotate(q, torch.as_tensor(scale * pts_b, dtype=torch.float64)).numpy()
    return rotated + pos_w[:, None, :]


def left_membrane_b(geometry: WingGeometry, opening: np.ndarray) -> np.ndarray:
    """The LEFT membrane polygon per frame, body frame, (F, 10, 3): the decagon, or the octagon with {1}
    repeated in the places of {2} and {3} (same drawing, one array shape); the right wing mirrors it in y."""
    pts = wing_points(geometry, torch.as_tensor(np.clip(opening, 0.0, 1.0), dtype=torch.float64))  # (F, 12, 2)
    dec = is_decagon(pts).numpy()  # (F,)
    octagon_10 = (OCTAGON[0], OCTAGON[0], *OCTAGON)
    order = np.where(dec[:, None], np.array(DECAGON), np.array(octagon_10))  # (F, 10)
    xy = np.take_along_axis(pts.numpy(), order[..., None], axis=1)
    return np.concatenate((xy, np.full((*xy.shape[:2], 1), geometry.membrane_z_m)), axis=-1)


def arm_segments_b(geometry: WingGeometry) -> np.ndarray:
    """Body-frame segments (5, 2, 3): origin -> motor for front-left, rear-left, rear-right, front-right,
    then the fuselage along x_b between the motor stations (drawn thicker, it shows the pitch)."""
    (fx, fo), (rx, ro) = geometry.front_motor_m, geometry.rear_motor_m
    motors = np.array([[fx, -fo, 0.0], [rx, -ro, 0.0], [rx, ro, 0.0], [fx, fo, 0.0]])  # left: y_b = -outboard
    arms = np.stack((np.zeros_like(motors), motors), axis=1)
    fuselage = np.array([[[rx, 0.0, 0.0], [fx, 0.0, 0.0]]])
    return np.concatenate((arms, fuselage))


def row_data(log, k: np.ndarray, env_index: int, geometry: WingGeometry, scale: float) -> dict[str, np.ndarray]:
    """Everything a row draws per frame f (k[f] = the log's state index), screen coordinates in m."""
    pos_w, quat = log.pos_w[env_index, k], log.quat_wb[env_index, k]  # (F, 3), (F, 4)
    origin = np.zeros_like(pos_w)
    left_b = left_membrane_b(geometry, log.opening[env_index, k])  # (F, 10, 3)
    right_b = left_b * np.array([1.0, -1.0, 1.0])
    arms_b = np.broadcast_to(arm_segments_b(geometry).reshape(1, 10, 3), (len(k), 10, 3))
    area_m2, _ = polygon_area_centroid(torch.as_tensor(left_b[..., :2]))
    pitch_ref = log.pitch_ref[env_index, k]
    ref_dir = np.stack((np.cos(pitch_ref), np.sin(pitch_ref)), axis=-1)  # nose-up pitch tilts x towards h
    return {
        "track": project(log.pos_w[env_index]),  # (K + 1, 2)
        "k": k,
        "arms_track": project(body_to_world(arms_b, quat, pos_w, scale)).reshape(-1, 5, 2, 2),
        "arms": project(body_to_world(arms_b, quat, origin, 1.0)).reshape(-1, 5, 2, 2),
        "left": project(body_to_world(left_b, quat, origin, 1.0)),  # (F, 10, 2), true scale, drone-centred
        "right": project(body_to_world(right_b, quat, origin, 1.0)),
        "ref": np.stack((-CLOSE_UP_M * ref_dir, CLOSE_UP_M * ref_dir), axis=1),  # (F, 2, 2)
        "area_cm2": 2e4 * area_m2.numpy(),  # both wings
        "opening": log.opening[env_index, k],
        "speed": log.vel_w[env_index, k, 0],
    }
