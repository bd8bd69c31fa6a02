"""Wing mechanism (paper §II-C, SPEC §3): servo -> 4-bar RRRR -> RRRP sliders -> membrane -> area, centroid.

The paper gives the equations but no dimensions; the geometry in `WingGeometry` is our design inside the
393.5 x 460.38 mm envelope and `flysquirrel wing` draws it. Everything here runs once, when the simulator is
built (`membrane_table`); the dynamics only interpolates the table (`interp_table`).

Construction of one wing (the LEFT one; the right wing is its mirror in y). The geometry is written in the
wing frame W: x_w = x_b (forward), y_w = -y_b (outboard, so the config holds positive spans); angles in W
turn from x_w towards y_w. The front arm runs from the origin (folded CoG) to the front-left motor, the
rear arm to the rear-left motor. One servo with a two-armed horn drives both sliders:

- servo shaft {11} (fixed, on the front arm). Horn arm 1 is the crank r2 of a 4-bar RRRR whose ground link
  r1 runs from {11} to the rocker pivot {12} (fixed, on the body behind the rear arm's root); coupler r3,
  rocker r4. The servo angle theta_0 is the crank angle from the ground link; the rocker angle theta_B
  follows from Freudenstein (Eq. 1-2).
- rear RRRP: an output arm of the rocker (length l_a, fixed offset angle on the rocker) ends at the pin {8};
  a rod l_c from {8} drives the rear slider {7} along the rear arm: s(theta) (SPEC §3).
- front RRRP: horn arm 2 (the front crank, fixed offset angle on the horn) ends at the pin {3}; a rod from
  {3} drives the front slider {4} along the front arm. Same slider formula, driven by theta_0 directly.
- each slider carries a rigid finger whose tip holds the membrane's outer corner: {5} (front), {6} (rear).
- fixed membrane clamps: {1} front root and {2} hem anchor, both on the front arm; {9} tail clamp and
  {10} side clamp on the body's side.

Membrane boundary, in order: {1} -> {2} -> {3} -> {4} -> {5} -> {6} -> {7} -> {8} -> {9} -> {10}.
The leading edge is glued to the front arm from {1} to {2}; from {2} a taut hem runs to the slider {4}.
While the front pin {3} is ahead of the front arm (folded side), it pushes the hem out into a small flap
{2}-{3}-{4} (the front rod {3}-{4} carries it): all ten points are vertices, a DECAGON. Opening turns the pin
back across the arm; when {1}, {3}, {4} are collinear the pin lies on the arm, and because {1}, {2}, {4} are
always on the arm, {2} and {3} are then both straight-angle vertices. Past that opening the hem runs
straight along the arm from {1} to {4} and {2}, {3} drop out: an OCTAGON {1, 4, 5, 6, 7, 8, 9, 10}
(paper Fig. 3b: "where {1}, {3}, {4} are in one straight line, it becomes a decagon when folded further and
an octagon when unfolded"). The flap has zero area at the switch, so the area is continuous there. The
trailing hem runs along the rear rod {7}-{8} and on to the tail clamp {9}. {11} and {12} are the two
fixed pivots: they set the moving points but are never vertices.

Area by the shoelace formula (Eq. 3), centroid by the standard polygon formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.config import WingGeometry
from flysquirrel.errors import ConfigError

NUM_POINTS = 12
DECAGON = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9)  # 0-based indices of {1}..{10}
OCTAGON = (0, 3, 4, 5, 6, 7, 8, 9)  # {2} and {3} dropped


def _as_tensor(x: Tensor | float, dtype: torch.dtype = torch.float64) -> Tensor:
    return x if isinstance(x, Tensor) else torch.as_tensor(x, dtype=dtype)


# ----------------------------------------------------------------------------- linkages


def freudenstein_output_angle(
    theta0_rad: Tensor | float, *, r1: float, r2: float, r3: float, r4: float, sigma: int
) -> Tensor:
    """Output (rocker) angle theta_B of a 4-bar RRRR for the input (crank) angle theta_0, rad in (-pi, pi].

    Both angles are measured from the ground link r1 (input pivot -> output pivot); r2 crank, r3 coupler,
    r4 rocker, any length unit. sigma = +1 or -1 picks the assembly mode. Raises ConfigError where the
    linkage cannot assemble (negative discriminant). Batched over the shape of theta0_rad.
    """
    if sigma not in (-1, 1):
        raise ConfigError(f"4-bar assembly mode sigma must be +1 or -1, got {sigma!r}")
    theta0 = _as_tensor(theta0_rad)
    # Eq. 2: R1 = r1/r2, R2 = r1/r4, R3 = (r1^2 + r2^2 - r3^2 + r4^2) / (2 r2 r4)
    big_r1, big_r2 = r1 / r2, r1 / r4
    big_r3 = (r1**2 + r2**2 - r3**2 + r4**2) / (2.0 * r2 * r4)
    # Eq. 1, R1 cos tB - R2 cos t0 + R3 = cos(t0 - tB), is P cos tB + Q sin tB + S = 0 with
    p = big_r1 - torch.cos(theta0)
    q = -torch.sin(theta0)
    s = big_r3 - big_r2 * torch.cos(theta0)
    disc = p**2 + q**2 - s**2
    bad = disc < 0
    if bool(bad.any()):
        deg = math.degrees(float(theta0.expand_as(disc)[bad].flatten()[0]))
        raise ConfigError(
            f"linkage cannot assemble at servo angle {deg:.2f} deg: 4-bar discriminant P^2+Q^2-S^2 = "
            f"{float(disc[bad].min()):.4g} < 0 for (r1, r2, r3, r4) = ({r1:g}, {r2:g}, {r3:g}, {r4:g}); "
            "fix: change the link lengths or narrow the servo range"
        )
    # tangent half-angle t = tan(tB/2): (S - P) t^2 + 2 Q t + (S + P) = 0
    theta_b = 2.0 * torch.atan2(-q + sigma * torch.sqrt(disc), s - p)
    return torch.atan2(torch.sin(theta_b), torch.cos(theta_b))  # wrap to (-pi, pi]


def coupler_angle(
    theta0_rad: Tensor | float, theta_b_rad: Tensor | float, *, r1: float, r2: float, r4: float
) -> Tensor:
    """Angle theta_3 of the coupler (crank pin -> rocker pin) from the ground link, rad (SPEC §3)."""
    theta0, theta_b = _as_tensor(theta0_rad), _as_tensor(theta_b_rad)
    # theta_3 = atan2(r4 sin tB - r2 sin t0, r1 + r4 cos tB - r2 cos t0)
    return torch.atan2(
        r4 * torch.sin(theta_b) - r2 * torch.sin(theta0),
        r1 + r4 * torch.cos(theta_b) - r2 * torch.cos(theta0),
    )


def slider_position(theta_rad: Tensor | float, *, crank_m: float, rod_m: float, offset_m: float, sigma: int) -> Tensor:
    """Slider position s of an RRRP chain, m (SPEC §3): s = l_a cos(theta) + sigma sqrt(l_c^2 - (l_a sin(theta) - e)^2).

    Frame: origin at the crank pivot, x along the slider axis, the axis at y = offset_m (e); theta is the
    crank angle from x, l_a = crank_m, l_c = rod_m. Raises ConfigError where the rod cannot reach the axis.
    """
    if sigma not in (-1, 1):
        raise ConfigError(f"slider assembly mode sigma must be +1 or -1, got {sigma!r}")
    theta = _as_tensor(theta_rad)
    reach = rod_m**2 - (crank_m * torch.sin(theta) - offset_m) ** 2
    bad = reach < 0
    if bool(bad.any()):
        deg = math.degrees(float(theta.expand_as(reach)[bad].flatten()[0]))
        raise ConfigError(
            f"slider linkage cannot assemble at crank angle {deg:.2f} deg: the rod ({rod_m:g} m) does not "
            f"reach the slider axis {offset_m:g} m from the pivot with a {crank_m:g} m crank; "
            "fix: lengthen the rod, shorten the crank or narrow the servo range"
        )
    return crank_m * torch.cos(theta) + sigma * torch.sqrt(reach)


# ----------------------------------------------------------------------------- the wing


def servo_angle_rad(geom: WingGeometry, opening: Tensor | float) -> Tensor:
    """Servo angle theta_0 = folded + a (open - folded), rad, for the opening a in [0, 1] (not clamped)."""
    a = _as_tensor(opening)
    folded = math.radians(geom.servo_folded_deg)
    return folded + a * geom.servo_range_rad


def _unit(angle: Tensor) -> Tensor:
    return torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1)


def _vec(xy: tuple[float, float], like: Tensor) -> Tensor:
    return torch.tensor(xy, dtype=like.dtype, device=like.device)


def _axis(angle_rad: float, like: Tensor) -> tuple[Tensor, Tensor]:
    """Unit vector u along an arm and its left normal n (u turned +90 deg in W)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return _vec((c, s), like), _vec((-s, c), like)


def _chain(geom: WingGeometry, opening: Tensor) -> dict[str, Tensor]:
    """All joints of the left wing's chain in the wing frame W (x forward, y outboard), each (N, 2), m."""
    a = _as_tensor(opening).reshape(-1)
    theta0 = servo_angle_rad(geom, a)  # (N,)
    theta_b = freudenstein_output_angle(
        theta0, r1=geom.r1_m, r2=geom.r2_m, r3=geom.r3_m, r4=geom.r4_m, sigma=geom.fourbar_sigma
    )
    psi = math.radians(geom.ground_link_deg)
    u_f, n_f = _axis(geom.front_axis_rad, a)
    u_r, n_r = _axis(geom.rear_axis_rad, a)
    servo = _vec(geom.servo_shaft_m, a)
    pivot = _vec(geom.rocker_pivot_m, a)
    # front RRRP on the horn: crank direction psi + theta_0 + offset, measured from the front arm axis
    front_dir = psi + theta0 + math.radians(geom.front_crank_offset_deg)
    s_f = slider_position(
        front_dir - geom.front_axis_rad,
        crank_m=geom.front_crank_m,
        rod_m=geom.front_rod_m,
        offset_m=geom.front_offset_m,
        sigma=geom.front_slider_sigma,
    )
    # rear RRRP on the rocker: output arm direction psi + theta_B + offset, from the rear arm axis
    rear_dir = psi + theta_b + math.radians(geom.rear_crank_offset_deg)
    s_r = slider_position(
        rear_dir - geom.rear_axis_rad,
        crank_m=geom.rear_crank_m,
        rod_m=geom.rear_rod_m,
        offset_m=geom.rear_offset_m,
        sigma=geom.rear_slider_sigma,
    )
    slider_f = servo + s_f[:, None] * u_f + geom.front_offset_m * n_f
    slider_r = pivot + s_r[:, None] * u_r + geom.rear_offset_m * n_r
    return {
        "theta0": theta0,
        "theta_b": theta_b,
        "crank_pin": servo + geom.r2_m * _unit(psi + theta0),
        "rocker_pin": pivot + geom.r4_m * _unit(psi + theta_b),
        "front_pin": servo + geom.front_crank_m * _unit(front_dir),
        "front_slider": slider_f,
        "rear_pin": pivot + geom.rear_crank_m * _unit(rear_dir),
        "rear_slider": slider_r,
        "front_axial_m": (slider_f * u_f).sum(-1),
        "rear_axial_m": (slider_r * u_r).sum(-1),
    }


def _to_body_left(xy_w: Tensor) -> Tensor:
    """Wing frame W -> body FRD x, y of the LEFT wing (y_b = -y_w)."""
    return xy_w * xy_w.new_tensor((1.0, -1.0))


def wing_points(geom: WingGeometry, opening: Tensor | float) -> Tensor:
    """The 12 points {1}..{12} of the LEFT wing, body FRD (x, y), m: (N,) -> (N, 12, 2) (see module doc)."""
    c = _chain(geom, _as_tensor(opening))
    n = c["theta0"].shape[0]
    like = c["theta0"]

    def fixed(xy: tuple[float, float]) -> Tensor:  # (N, 2)
        return _vec(xy, like).expand(n, 2)

    u_f, _ = _axis(geom.front_axis_rad, like)
    pts_w = torch.stack(
        (
            (geom.front_root_m * u_f).expand(n, 2),  # {1}, on the front arm
            (geom.front_hem_m * u_f).expand(n, 2),  # {2}, on the front arm
            c["front_pin"],  # {3}
            c["front_slider"],  # {4}
            c["front_slider"] + _vec(geom.front_finger_m, like),  # {5}
            c["rear_slider"] + _vec(geom.rear_finger_m, like),  # {6}
            c["rear_slider"],  # {7}
            c["rear_pin"],  # {8}
            fixed(geom.tail_clamp_m),  # {9}
            fixed(geom.side_clamp_m),  # {10}
            fixed(geom.servo_shaft_m),  # {11}
            fixed(geom.rocker_pivot_m),  # {12}
        ),
        dim=1,
    )
    return _to_body_left(pts_w)


def fourbar_pins(geom: WingGeometry, opening: Tensor | float) -> tuple[Tensor, Tensor]:
    """Crank pin and rocker pin of the LEFT wing's 4-bar, body FRD (x, y), m: (N,) -> (N, 2), (N, 2)."""
    c = _chain(geom, _as_tensor(opening))
    return _to_body_left(c["crank_pin"]), _to_body_left(c["rocker_pin"])


def _cross2(a: Tensor, b: Tensor) -> Tensor:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def collinearity_134(points: Tensor) -> Tensor:
    """Signed test of {1}, {3}, {4}: > 0 while the pin {3} is ahead of the front arm (decagon), 0 on it, m^2.

    cross({4} - {1}, {3} - {1}), signed so that the membrane side (the tail clamp {9}) is negative; works on
    either wing. (..., 12, 2) -> (...).
    """
    p1, p3, p4, p9 = points[..., 0, :], points[..., 2, :], points[..., 3, :], points[..., 8, :]
    c3 = _cross2(p4 - p1, p3 - p1)
    return -c3 * torch.sign(_cross2(p4 - p1, p9 - p1))


def is_decagon(points: Tensor) -> Tensor:
    """True where the membrane is a decagon (pin {3} ahead of the front arm), (..., 12, 2) -> (...) bool."""
    return collinearity_134(points) > 0


def membrane_polygon(points: Tensor) -> Tensor:
    """Ordered membrane boundary for one opening: (12, 2) -> (10, 2) decagon or (8, 2) octagon."""
    if points.shape != (NUM_POINTS, 2):
        raise ValueError(f"membrane_polygon takes the (12, 2) points of one opening, got {tuple(points.shape)}")
    return points[list(DECAGON if bool(is_decagon(points)) else OCTAGON)]


def polygon_area_centroid(xy: Tensor) -> tuple[Tensor, Tensor]:
    """Area (shoelace, Eq. 3) and centroid of simple polygons, batched: (..., K, 2) -> (...), (..., 2).

    A = 1/2 |sum_i c_i| with c_i = x_i y_{i+1} - x_{i+1} y_i, and C = sum_i (p_i + p_{i+1}) c_i / (6 A_s)
    with A_s = sum_i c_i / 2 the signed area, so either vertex order gives the same centroid.
    """
    x, y = xy[..., 0], xy[..., 1]
    x1, y1 = torch.roll(x, -1, dims=-1), torch.roll(y, -1, dims=-1)
    cross = x * y1 - x1 * y  # (..., K)
    signed = 0.5 * cross.sum(-1)
    cx = ((x + x1) * cross).sum(-1) / (6.0 * signed)
    cy = ((y + y1) * cross).sum(-1) / (6.0 * signed)
    return signed.abs(), torch.stack((cx, cy), dim=-1)


def wing_area_centroid(geom: WingGeometry, opening: Tensor | float) -> tuple[Tensor, Tensor, Tensor]:
    """Area (N,) m^2, centroid (N, 2) body x, y, m, and vertex count (N,) of the LEFT wing's membrane."""
    pts = wing_points(geom, opening)  # (N, 12, 2)
    area_d, cen_d = polygon_area_centroid(pts[:, list(DECAGON)])
    area_o, cen_o = polygon_area_centroid(pts[:, list(OCTAGON)])
    dec = is_decagon(pts)  # (N,)
    area = torch.where(dec, area_d, area_o)
    centroid = torch.where(dec[:, None], cen_d, cen_o)
    vertices = torch.where(dec, len(DECAGON), len(OCTAGON))
    return area, centroid, vertices


def polygon_is_simple(xy: Tensor) -> Tensor:
    """True where no two non-adjacent edges of the closed polygon cross: (..., K, 2) -> (...) bool."""
    k = xy.shape[-2]
    a, b = xy, torch.roll(xy, -1, dims=-2)  # edge i runs a_i -> b_i
    a1, b1, a2, b2 = a[..., :, None, :], b[..., :, None, :], a[..., None, :, :], b[..., None, :, :]
    # proper crossing: each edge's ends lie strictly on both sides of the other's line
    d1, d2 = _cross2(b1 - a1, a2 - a1), _cross2(b1 - a1, b2 - a1)
    d3, d4 = _cross2(b2 - a2, a1 - a2), _cross2(b2 - a2, b1 - a2)
    hit = (d1 * d2 < 0) & (d3 * d4 < 0)  # (..., K, K)
    i = torch.arange(k)
    gap = (i[None, :] - i[:, None]) % k
    hit = hit & (gap > 1) & (gap < k - 1)  # neighbours share a vertex
    return ~hit.flatten(-2).any(-1)


def switch_opening(geom: WingGeometry, *, num: int = 201, iters: int = 60) -> float | None:
    """Opening in [0, 1] where {1}, {3}, {4} get collinear (decagon -> octagon), by bisection; None if none."""
    grid = torch.linspace(0.0, 1.0, num, dtype=torch.float64)
    f = collinearity_134(wing_points(geom, grid))
    change = torch.nonzero((f[:-1] > 0) & (f[1:] <= 0)).flatten()
    if change.numel() == 0:
        return None
    lo, hi = float(grid[change[0]]), float(grid[change[0] + 1])
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if float(collinearity_134(wing_points(geom, mid))[0]) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def validate_geometry(geom: WingGeometry, *, num: int = 361) -> None:
    """Sweep the servo range; raise ConfigError if anywhere in it the chain cannot assemble, a slider leaves
    its arm, a point leaves the envelope or the membrane polygon crosses itself."""
    grid = torch.linspace(0.0, 1.0, num, dtype=torch.float64)
    c = _chain(geom, grid)  # raises where a linkage cannot assemble
    for name, axial, arm in (
        ("front", c["front_axial_m"], geom.front_arm_m),
        ("rear", c["rear_axial_m"], geom.rear_arm_m),
    ):
        off = (axial <= 0) | (axial >= arm)
        if bool(off.any()):
            a = float(grid[off][0])
            raise ConfigError(
                f"the {name} slider leaves its arm at opening {a:.3f} (at {float(axial[off][0]):.4f} m, arm "
                f"{arm:.4f} m); fix: change wing.{name}_rod_m or wing.{name}_crank_m"
            )
    pts = wing_points(geom, grid)
    half_l, half_w = 0.5 * geom.envelope_m[0], 0.5 * geom.envelope_m[1]
    out = (pts[..., 0].abs() > half_l) | (pts[..., 1].abs() > half_w)  # (num, 12)
    if bool(out.any()):
        i, k = (int(v) for v in torch.nonzero(out)[0])
        length_mm, width_mm = (1e3 * v for v in geom.envelope_m)
        raise ConfigError(
            f"wing point {{{k + 1}}} leaves the {length_mm:.1f} x {width_mm:.2f} mm envelope at opening "
            f"{float(grid[i]):.3f}; fix: shorten the fingers, rods or cranks in wing.*"
        )
    dec = is_decagon(pts)
    simple = torch.where(dec, polygon_is_simple(pts[:, list(DECAGON)]), polygon_is_simple(pts[:, list(OCTAGON)]))
    if not bool(simple.all()):
        a = float(grid[~simple][0])
        raise ConfigError(
            f"the membrane polygon crosses itself at opening {a:.3f}; fix: move the clamps "
            "(wing.tail_clamp_m, side_clamp_m) or the fingers so the boundary {1}..{10} stays simple"
        )


# ----------------------------------------------------------------------------- the table the simulator uses


@dataclass(frozen=True)
class MembraneTable:
    """Membrane area and centroid of both wings on a uniform opening grid (interpolated at run time)."""

    opening: Tensor  # (M,) in [0, 1], uniform
    area_m2: Tensor  # (M,) total area of BOTH wings, m^2
    centroid_b_m: Tensor  # (M, 3) area centroid of both wings together, body FRD, m (y = 0)
    left_centroid_b_m: Tensor | None = None  # (M, 3) the LEFT wing's own centroid, m (y < 0; right: y mirrored)


def membrane_table(geom: WingGeometry, num: int = 101, *, dtype: torch.dtype = torch.float64) -> MembraneTable:
    """Tabulate both wings' membrane area and centroid at `num` uniform openings in [0, 1].

    Validates the geometry first (ConfigError if it cannot assemble). The right wing mirrors the left in y,
    so the pair's centroid has the left wing's x, y = 0, and z = the membrane plane; `left_centroid_b_m` keeps
    the left wing's own y (the two-wing model, sim/wing_pair.py).
    """
    if num < 2:
        raise ConfigError(f"membrane_table needs num >= 2 openings, got {num}")
    validate_geometry(geom)
    opening = torch.linspace(0.0, 1.0, num, dtype=torch.float64)
    area, centroid, _ = wing_area_centroid(geom, opening)
    plane_z = torch.full_like(area, geom.membrane_z_m)
    centroid_b = torch.stack((centroid[:, 0], torch.zeros_like(area), plane_z), dim=-1)
    left_b = torch.stack((centroid[:, 0], centroid[:, 1], plane_z), dim=-1)
    return MembraneTable(opening=opening.to(dtype), area_m2=(2.0 * area).to(dtype), centroid_b_m=centroid_b.to(dtype),
                         left_centroid_b_m=left_b.to(dtype))


def interp_table(table: MembraneTable, opening: Tensor) -> tuple[Tensor, Tensor]:
    """Linear interpolation, opening clamped to [0, 1]: (N,) -> area (N,) m^2, centroid (N, 3) m.

    The table must be on the opening's device; the result has the table's dtype.
    """
    m = table.opening.shape[0]
    x = opening.clamp(0.0, 1.0) * (m - 1)  # uniform grid: index space
    i0 = x.floor().long().clamp(max=m - 2)
    w = (x - i0.to(x.dtype)).to(table.area_m2.dtype)
    area = table.area_m2[i0] * (1 - w) + table.area_m2[i0 + 1] * w
    centroid = table.centroid_b_m[i0] * (1 - w)[:, None] + table.centroid_b_m[i0 + 1] * w[:, None]
    return area, centroid
