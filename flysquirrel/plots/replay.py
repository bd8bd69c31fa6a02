"""Interactive 3D replay of flights as a Rerun recording (.rrd): `rerun file.rrd` opens it.

What a video cannot show: turn the scene, scrub the time, read the forces. Per flight an entity tree
under world/<flight>/ with the vehicle at its logged pose, the membranes at the logged opening, each
motor's thrust and the wing's aerodynamic force as arrows, and time series of speed, pitch (and its
reference), thrust saturation, wing command and opening, all on one `time` axis in seconds.

Frames (SPEC §1): the world is NED (x forward, y right, z down) and is logged as ViewCoordinates.FRD,
so the viewer puts up at -z and the drone flies upright; the body is FRD and its entity's transform is
the logged quaternion. The body entity's origin is the FOLDED CoG (the point the motor positions and the
membrane table are given from), placed at pos_w - R(q) (cog_x, 0, 0): the logged position is the
CURRENT CoG, which moves back by cog_x = cog_shift * opening as the wings open.

The wing force is recomputed from the log with the simulator's own `body_wrench` (thrust and fuselage
drag set to zero, nominal k_L = k_D = 1, no wind). The log has no body rate; it is estimated from the
attitude, w_b = 2 vec(q* dq/dt) with dq/dt by central differences (the w x r_c term of the air speed
at the centroid is small: r_c is a few cm).

Flights are laid side by side: flight i is shifted by i * LANE_M along y (a static transform, named in
the recording's description), so two flights of the same reference do not overlap.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import torch

from flysquirrel.config import FlightConfig, WingGeometry
from flysquirrel.errors import DataError, UserError
from flysquirrel.io import atomic_path
from flysquirrel.plots.sideview import arm_segments_b, left_membrane_b
from flysquirrel.rollout import FlightLog
from flysquirrel.sim.dynamics import DynamicsParams, body_wrench, interp_uniform
from flysquirrel.sim.rotation import quat_conj, quat_mul, quat_rotate
from flysquirrel.sim.trajectory import ReferenceTimes

LANE_M = 1.0
"""Lateral spacing of the flights in the scene, m (the drone is 0.46 m wide)."""
THRUST_M_PER_N = 0.1
"""Thrust arrow length per newton (hover thrust 1.6 N per motor: 0.16 m)."""
WING_FORCE_M_PER_N = 1.0
"""Wing force arrow length per newton: the force peaks near 0.3 N (effective area 69 cm^2), 10x the
thrust scale or it would be a dot; the recording's description names both scales."""
ROTOR_RADIUS_M = 0.0635
"""Drawn rotor disc radius (5 inch propeller); drawing only, the model has no rotor size."""
COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189))
"""Flight colours (matplotlib's C0..C4, as in the video)."""


def entity_name(label: str) -> str:
    """A flight label as one entity-path part: 'nominal (folded)' -> 'nominal_folded'."""
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_") or "flight"


def body_rate_from_quat(quat_wb: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Body rate w_b = 2 vec(q* dq/dt), rad/s, (K, 4) w-x-y-z and (K,) s -> (K, 3); dq/dt by central
    differences (one-sided at the ends). Exact to O(dt^2) for a smooth attitude."""
    q = torch.as_tensor(quat_wb, dtype=torch.float64)
    q_dot = torch.as_tensor(np.gradient(quat_wb.astype(np.float64), time_s, axis=0))
    return (2.0 * quat_mul(quat_conj(q), q_dot))[:, 1:].numpy()


def wing_force_b(log: FlightLog, env_index: int, params: DynamicsParams) -> tuple[np.ndarray, np.ndarray]:
    """The wing's aerodynamic force, body frame, N, (K + 1, 3), and where it acts: the membrane centroid,
    body frame from the folded CoG, m, (K + 1, 3). Nominal coefficients, no wind."""
    k = len(log.time_s)
    vel_w = torch.as_tensor(log.vel_w[env_index], dtype=torch.float64)
    quat = torch.as_tensor(log.quat_wb[env_index], dtype=torch.float64)
    ang_vel_b = torch.as_tensor(body_rate_from_quat(log.quat_wb[env_index], log.time_s))
    opening = torch.as_tensor(log.opening[env_index], dtype=torch.float64)
    zeros = torch.zeros(k, 3, dtype=torch.float64)
    # no thrust, no fuselage drag: what is left of the body wrench is the wing's flat-plate force
    wing_only = dataclasses.replace(params, body_drag_cda_m2=0.0)
    force_b, _ = body_wrench(vel_w, quat, ang_vel_b, torch.zeros(k, 4, dtype=torch.float64), opening,
                             torch.ones(k, 2, dtype=torch.float64), zeros, params=wing_only)
    centroid_b = interp_uniform(params.wing_centroid_b, opening)
    return force_b.numpy(), centroid_b.numpy()


def ear_clip(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles (V - 2) of a simple polygon (V, 2), either orientation, by ear clipping: the membrane is
    not convex (two reflex corners) nor star-shaped from any corner, so a fan would fold over."""
    pts = [tuple(map(float, p)) for p in poly]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    sign = 1.0 if sum(cross((0.0, 0.0), pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))) > 0 else -1.0
    left, tris = list(range(len(pts))), []
    while len(left) > 3:
        for j in range(len(left)):
            a, b, c = left[j - 1], left[j], left[(j + 1) % len(left)]
            if sign * cross(pts[a], pts[b], pts[c]) <= 0:
                continue  # reflex (or straight) corner: not an ear
            inside = any(min(sign * cross(pts[a], pts[b], pts[p]), sign * cross(pts[b], pts[c], pts[p]),
                             sign * cross(pts[c], pts[a], pts[p])) >= 0 for p in left if p not in (a, b, c))
            if not inside:
                tris.append((a, b, c))
                del left[j]
                break
        else:
            raise DataError("replay: the membrane polygon is not simple; cannot triangulate it")
    return [*tris, tuple(left)]


def membrane_mesh(geometry: WingGeometry, opening: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Both membranes per state, body FRD: vertices (2V, 3), left wing first, right = its mirror in y, and
    triangles (2 (V - 2), 3); V = 10 (decagon) or 8 (octagon, the padding of `left_membrane_b` dropped)."""
    left = left_membrane_b(geometry, opening)  # (K, 10, 3); an octagon repeats {1} in places 0..2
    verts, tris = [], []
    for poly in left:
        keep = np.r_[True, np.any(np.abs(np.diff(poly, axis=0)) > 0, axis=-1)]  # drop repeated points
        p = poly[keep]
        t = np.array(ear_clip(p[:, :2]), dtype=np.uint32)
        verts.append(np.concatenate((p, p * np.array([1.0, -1.0, 1.0]))))
        tris.append(np.concatenate((t, t + len(p))))
    return verts, tris


def _circle(center: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return center + radius * np.stack((np.cos(a), np.sin(a), 0.0 * a), axis=-1)


def write_rrd(
    logs: dict[str, FlightLog],
    times: ReferenceTimes,
    path: Path,
    *,
    geometry: WingGeometry | None = None,
    flight: FlightConfig = FlightConfig(),
    env_index: int = 0,
) -> Path:
    """Write the recording (atomically) to `path` and return it. logs[label] = FlightLog of the reference
    whose knots are `times`; env `env_index` of each is replayed. geometry: the wing drawn (default: the
    flight config's, which also gives the motor positions, the CoG shift and the aero parameters)."""
    try:
        import rerun as rr
    except ImportError as err:
        raise UserError("rerun-sdk is not installed; pip install -e '.[replay]'") from err
    if not logs:
        raise DataError("replay: no flight logs given; pass at least one label")
    names = {label: entity_name(label) for label in logs}
    if len(set(names.values())) < len(names):
        raise DataError(f"replay: flight labels {list(logs)} give the same entity name; rename one")
    for label, log in logs.items():
        if not 0 <= env_index < log.pos_w.shape[0]:
            raise DataError(f"flight log {label!r} has {log.pos_w.shape[0]} env(s); env_index {env_index} "
                            "is out of range")
    geometry = flight.wing if geometry is None else geometry
    params = DynamicsParams.from_config(flight, dtype=torch.float64)
    rec = rr.RecordingStream("flysquirrel", recording_id=f"replay-{Path(path).stem}")
    with atomic_path(path) as tmp:
        rec.save(tmp, default_blueprint=_blueprint(logs, env_index))
        rec.log("world", rr.ViewCoordinates.FRD, static=True)  # NED world: up is -z
        rec.log("description", rr.TextDocument(_description(logs, times), media_type="text/markdown"), static=True)
        rec.send_columns("events", indexes=[rr.TimeColumn("time", duration=[times.t_a, times.t_b, times.t_c,
                                                                             times.t_d])],
                         columns=rr.TextLog.columns(text=["A: peak acceleration", "B: end of acceleration",
                                                          "C: peak deceleration", "D: end (T)"]))
        for i, (label, log) in enumerate(logs.items()):
            _log_flight(rec, rr, f"world/{names[label]}", names[label], label, log, i, env_index, geometry, params)
        rec.flush()
        rec.disconnect()  # closes the file (footer written) before it is renamed
    return Path(path)


def _log_flight(rec, rr, root: str, name: str, label: str, log: FlightLog, i: int, env_index: int,
                geometry: WingGeometry, params: DynamicsParams) -> None:
    """One flight's entity tree (root = world/<name>) and its time series (plots/*/<name>)."""
    color = COLORS[i % len(COLORS)]
    t_state, t_step = log.time_s, log.time_s[:-1]
    states = [rr.TimeColumn("time", duration=t_state)]
    steps = [rr.TimeColumn("time", duration=t_step)]
    k = len(t_state)
    quat = log.quat_wb[env_index].astype(np.float64)  # (K + 1, 4) w, x, y, z
    opening = log.opening[env_index].astype(np.float64)
    # body entity origin = folded CoG = current CoG - R(q) (cog_x, 0, 0)
    cog_b = np.stack((params.cog_shift_m * opening, 0.0 * opening, 0.0 * opening), axis=-1)
    shift_w = quat_rotate(torch.as_tensor(quat), torch.as_tensor(cog_b)).numpy()
    origin_w = log.pos_w[env_index].astype(np.float64) - shift_w

    rec.log(root, rr.Transform3D(translation=[0.0, i * LANE_M, 0.0]), static=True)
    rec.log(f"{root}/track", rr.LineStrips3D([log.pos_w[env_index]], colors=[color], radii=0.01,
                                             labels=[label]), static=True)
    body = f"{root}/body"
    rec.send_columns(body, indexes=states, columns=rr.Transform3D.columns(
        translation=origin_w, quaternion=np.roll(quat, -1, axis=-1)))  # rerun takes x, y, z, w
    arms = arm_segments_b(geometry)  # (5, 2, 3): 4 arms, then the fuselage
    motors = params.motor_pos_b.numpy()  # (4, 3): 1 front-left, 2 rear-left, 3 rear-right, 4 front-right
    rec.log(f"{body}/frame", rr.LineStrips3D(list(arms), colors=[(40, 40, 40)], radii=[0.006] * 4 + [0.012]),
            static=True)
    rec.log(f"{body}/rotors", rr.LineStrips3D([_circle(m, ROTOR_RADIUS_M) for m in motors], colors=[(90, 90, 90)],
                                              radii=0.003, labels=["1", "2", "3", "4"]), static=True)

    verts, tris = membrane_mesh(geometry, opening)
    rec.log(f"{body}/membrane", rr.Mesh3D.from_fields(face_rendering=rr.components.MeshFaceRendering.DoubleSided,
                                                      albedo_factor=(*color, 150)), static=True)
    rec.send_columns(f"{body}/membrane", indexes=states, columns=[
        *rr.Mesh3D.columns(vertex_positions=np.concatenate(verts)).partition([len(v) for v in verts]),
        *rr.Mesh3D.columns(triangle_indices=np.concatenate(tris)).partition([len(t) for t in tris]),
    ])
    thrust = log.thrust_n[env_index].astype(np.float64)  # (K + 1, 4) N, along -z_b
    thrust_vec = np.zeros((k, 4, 3))
    thrust_vec[..., 2] = -THRUST_M_PER_N * thrust
    rec.log(f"{body}/thrust", rr.Arrows3D.from_fields(colors=[(200, 40, 40)], radii=0.005), static=True)
    rec.send_columns(f"{body}/thrust", indexes=states, columns=rr.Arrows3D.columns(
        origins=np.broadcast_to(motors, (k, 4, 3)).reshape(-1, 3), vectors=thrust_vec.reshape(-1, 3)).partition(
        [4] * k))
    force_b, centroid_b = wing_force_b(log, env_index, params)
    rec.log(f"{body}/wing_force", rr.Arrows3D.from_fields(colors=[(30, 150, 60)], radii=0.006), static=True)
    rec.send_columns(f"{body}/wing_force", indexes=states, columns=rr.Arrows3D.columns(
        origins=centroid_b, vectors=WING_FORCE_M_PER_N * force_b))

    def series(entity: str, index, values: np.ndarray, name: str, dashed: bool = False) -> None:
        shade = tuple(int(0.55 * c + 0.45 * 255) for c in color) if dashed else color
        rec.log(entity, rr.SeriesLines(colors=[shade], names=[name], widths=[1.5 if dashed else 2.5]), static=True)
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values.astype(np.float64)))

    series(f"plots/speed/{name}", states, log.vel_w[env_index, :, 0], label)
    series(f"plots/pitch/{name}/actual", states, np.degrees(log.pitch[env_index]), label)
    series(f"plots/pitch/{name}/reference", states, np.degrees(log.pitch_ref[env_index]), f"{label} ref", True)
    series(f"plots/wing/{name}/opening", states, opening, f"{label} opening")
    series(f"plots/wing/{name}/command", steps, log.wing_cmd[env_index], f"{label} command", True)
    series(f"plots/saturated/{name}", steps, log.saturated[env_index].astype(np.float64), label)


def _blueprint(logs: dict[str, FlightLog], env_index: int):
    """3D scene on the left, the time series stacked on the right, the time panel open. The eye starts on
    the right of the flights (+y) and above them (-z), up = -z: x (forward) runs left to right, as in the
    video's side view."""
    import rerun.blueprint as rrb

    track = np.concatenate([log.pos_w[env_index] + [0.0, i * LANE_M, 0.0] for i, log in enumerate(logs.values())])
    lo, hi = track.min(axis=0), track.max(axis=0)
    mid, span = 0.5 * (lo + hi), max(float(hi[0] - lo[0]), 1.0)
    eye = rrb.EyeControls3D(position=mid + [0.0, 0.9 * span, -0.35 * span], look_target=mid, eye_up=[0.0, 0.0, -1.0])

    plots = [("speed", "forward speed v_x [m/s]"), ("pitch", "pitch and reference [deg]"),
             ("wing", "wing command and opening [0..1]"), ("saturated", "thrust saturated [0/1]")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="flights (NED, FRD body)", eye_controls=eye),
                         rrb.TextLogView(origin="events", name="reference knots"), row_shares=[5, 1]),
            rrb.Vertical(*(rrb.TimeSeriesView(origin=f"plots/{key}", name=title) for key, title in plots)),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="expanded"),
        collapse_panels=False,
    )


def _description(logs: dict[str, FlightLog], times: ReferenceTimes) -> str:
    lanes = ", ".join(f"`{entity_name(label)}` ({label}) at y = {i * LANE_M:g} m" for i, label in enumerate(logs))
    return (
        "# flysquirrel replay\n\n"
        f"Reference T = {times.t_d:g} s: A {times.t_a:.3f} s, B {times.t_b:.3f} s, C {times.t_c:.3f} s, "
        f"D {times.t_d:.3f} s, rest to {times.t_end:.3f} s.\n\n"
        "World NED (x forward, y right, z down; up is -z), body FRD, origin at the folded CoG.\n\n"
        f"Flights side by side: {lanes}.\n\n"
        f"Arrows: red = motor thrust along -z_b, {THRUST_M_PER_N:g} m per N (motors 1 front-left, 2 rear-left, "
        f"3 rear-right, 4 front-right); green = wing aerodynamic force at the membrane centroid, "
        f"{WING_FORCE_M_PER_N:g} m per N (nominal k_L = k_D = 1, no wind; body rate estimated from the "
        "attitude).\n"
    )
