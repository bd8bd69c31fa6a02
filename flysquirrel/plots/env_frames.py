"""The side-view frames of the gymnasium envs (`flysquirrel.gym`: `render()`), one per env, drawn with Pillow.

The frame is the side view of the GIF (`plots/sideview.py`: the same projection, membrane polygons and arms),
FRAME_HEIGHT x FRAME_WIDTH RGB uint8, drawn at twice the size and averaged down (anti-aliasing); no matplotlib
figure per step (15-30 ms a frame on the shared 2-core CPU, where one step of one drone takes 5-10 ms):
    header     time, forward speed, wing opening and membrane area of both wings
    left       the track so far (x forward, altitude h = -z up), the drone magnified on it, states A-D once passed;
               the panel spans where the drone would be at the end had it never braked (fixed per reference)
    right      a close-up at true scale that follows the drone: far (left) wing, arms, near (right) wing,
               the reference pitch dashed
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont

from flysquirrel.config import WingGeometry
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.plots.sideview import (
    CLOSE_UP_M,
    DRONE_FRACTION,
    arm_segments_b,
    body_to_world,
    left_membrane_b,
    project,
)
from flysquirrel.sim.flight import FlightState, reference_at
from flysquirrel.sim.wing import polygon_area_centroid

FRAME_WIDTH, FRAME_HEIGHT = 480, 288
"""Frame size, pixels (both multiples of 16, as video encoders want)."""
_SS = 2  # supersampling: drawn at 2x, then downsampled (Pillow draws polygons without anti-aliasing)
_HEADER, _CLOSE_W = 22, 180  # header height and close-up width, pixels of the final frame
_COLOR, _GREY, _INK = (31, 119, 180), (190, 190, 190), (20, 20, 20)


@dataclasses.dataclass(frozen=True)
class _Panel:
    """The track panel of one reference duration: world x range and the drone's magnification."""

    x_lo_m: float
    x_hi_m: float
    scale: float
    """The drone on the track is drawn this many times its size (it would be a dot)."""


class SideView:
    """The side view of a SideViewVecEnv's envs: each env's track of its current episode (N, K + 1, 3) on the
    env's device (written at the env's step index, so an autoreset simply starts over), and the frames."""

    def __init__(self, env: FlySquirrelVecEnv) -> None:
        self.env, self.geometry = env, env.flight.wing
        model = env.model
        self.track_w = torch.zeros(env.num_envs, int(model.num_steps.max()) + 1, 3, device=env.device,
                                   dtype=env.dtype)
        self.panels = [_panel(model.force_ref[d].double().cpu().numpy(), int(model.step_at_b[d]),
                              int(model.num_steps[d]), model.dt_s, env.flight.vehicle.gravity_m_s2, self.geometry)
                       for d in range(len(model.times))]
        self.shown: FlightState = env.fs
        self.version = 0
        self.font = ImageFont.load_default(size=11 * _SS)
        self.small = ImageFont.load_default(size=9 * _SS)
        self._backgrounds: dict[int, Image.Image] = {}  # reference index -> the track panel's static part

    def record(self, fs: FlightState) -> None:
        """Make `fs` the drawn state and write its positions into the tracks."""
        rows = torch.arange(self.env.num_envs, device=self.env.device)
        self.track_w[rows, fs.step.clamp(max=self.track_w.shape[1] - 1)] = fs.vehicle.pos_w
        self.shown = fs
        self.version += 1

    def frames(self) -> SideViewFrames:
        return SideViewFrames(self, self.version)

    def draw(self, i: int) -> np.ndarray:
        """Env i's frame, (FRAME_HEIGHT, FRAME_WIDTH, 3) uint8."""
        fs, model = self.shown, self.env.model
        v = fs.vehicle
        step, d = int(fs.step[i]), int(fs.dur_idx[i])
        pitch_ref = float(reference_at(model, fs.step[i : i + 1], fs.dur_idx[i : i + 1])[0][0])
        quat = v.quat_wb[i : i + 1].double().cpu().numpy()  # (1, 4)
        pos = v.pos_w[i : i + 1].double().cpu().numpy()  # (1, 3)
        opening = v.wing_opening[i]  # () or (2,) = (left, right) with EnvConfig.wings = 'differential'
        opening_l, opening_r = (float(opening), float(opening)) if opening.dim() == 0 else opening.tolist()
        track = project(self.track_w[i, : step + 1].double().cpu().numpy())  # (k + 1, 2) screen m
        panel = self.panels[d]
        # the GIF's geometry (plots/animation.py): membranes at the actual opening, arms, oblique projection
        left_b = left_membrane_b(self.geometry, np.array([opening_l]))  # (1, 10, 3)
        right_own = left_b if opening.dim() == 0 else left_membrane_b(self.geometry, np.array([opening_r]))
        right_b = right_own * np.array([1.0, -1.0, 1.0])  # the right wing: the left one mirrored at its opening
        arms_b = arm_segments_b(self.geometry).reshape(1, 10, 3)
        area_m2, _ = polygon_area_centroid(torch.as_tensor(left_b[..., :2]))
        area_r_m2, _ = polygon_area_centroid(torch.as_tensor(right_own[..., :2]))
        centred = np.zeros((1, 3))
        far, near = (project(body_to_world(b, quat, centred, 1.0))[0] for b in (left_b, right_b))  # (10, 2)
        arms = project(body_to_world(arms_b, quat, centred, 1.0))[0].reshape(5, 2, 2)
        arms_track = project(body_to_world(arms_b, quat, pos, panel.scale))[0].reshape(5, 2, 2)

        frame = Image.new("RGB", (FRAME_WIDTH * _SS, FRAME_HEIGHT * _SS), "white")
        top, split = _HEADER * _SS, (FRAME_WIDTH - _CLOSE_W) * _SS
        frame.paste(self._track_panel(track, arms_track, panel, step, d, (split, frame.height - top)), (0, top))
        frame.paste(self._close_up(far, near, arms, pitch_ref, (frame.width - split, frame.height - top)),
                    (split, top))
        draw = ImageDraw.Draw(frame)
        wings = f"wing {opening_l:.2f}" if opening.dim() == 0 else f"wings L {opening_l:.2f} R {opening_r:.2f}"
        header = (f"t = {step * model.dt_s:.2f} s    v_x {float(v.vel_w[i, 0]):5.2f} m/s    {wings}, "
                  f"{1e4 * float(area_m2[0] + area_r_m2[0]):.0f} cm^2")
        draw.text((6 * _SS, 4 * _SS), header, fill=_INK, font=self.font)
        draw.line([(0, top), (frame.width, top)], fill=_GREY, width=_SS)
        draw.line([(split, top), (split, frame.height)], fill=_GREY, width=_SS)
        return np.asarray(frame.resize((FRAME_WIDTH, FRAME_HEIGHT), Image.Resampling.BOX), dtype=np.uint8)

    def _track_panel(self, track, arms_track, panel: _Panel, step: int, d: int, size) -> Image.Image:
        """The track so far, aspect equal, x over the panel's range, h = 0 (the start) in the middle."""
        w, h = size
        ppm = w / (panel.x_hi_m - panel.x_lo_m)

        def px(p: np.ndarray) -> list[tuple[float, float]]:
            return [(float((x - panel.x_lo_m) * ppm), float(0.5 * h - y * ppm)) for x, y in np.atleast_2d(p)]

        if d not in self._backgrounds:  # the static part once per reference (as the GIF blits)
            img = Image.new("RGB", size, "white")
            draw = ImageDraw.Draw(img)
            for x in range(math.ceil(panel.x_lo_m), math.floor(panel.x_hi_m) + 1):  # a tick per metre
                [(u, _)] = px(np.array([x, 0.0]))
                draw.line([(u, h - 6 * _SS), (u, h)], fill=_GREY, width=_SS)
                draw.text((u + 2 * _SS, h - 14 * _SS), f"{x} m" if x == 0 else str(x), fill=_GREY, font=self.small)
            draw.text((4 * _SS, 2 * _SS), f"drone drawn x{panel.scale:.0f}", fill=_GREY, font=self.small)
            self._backgrounds[d] = img
        img = self._backgrounds[d].copy()
        draw = ImageDraw.Draw(img)
        if len(track) > 1:
            draw.line(px(track), fill=_COLOR, width=2 * _SS)
        times = self.env.model.times[d]
        for name, t_knot in zip("ABCD", (times.t_a, times.t_b, times.t_c, times.t_d), strict=True):
            k = round(t_knot / self.env.model.dt_s)
            if k <= step:  # marked where the drone was at the knot, once it got there
                [(u, y)] = px(track[k])
                draw.line([(u, y - 5 * _SS), (u, y + 5 * _SS)], fill=_INK, width=_SS)
                draw.text((u, y - 7 * _SS), name, fill=_INK, font=self.small, anchor="mb")
        for j, seg in enumerate(arms_track):  # the fuselage (last) thicker: it shows the pitch
            draw.line(px(seg), fill=_INK, width=(2 if j == 4 else 1) * _SS)
        return img

    def _close_up(self, far, near, arms, pitch_ref: float, size) -> Image.Image:
        """True scale, centred on the drone: the reference pitch dashed, far wing, arms, near wing."""
        img = Image.new("RGB", size, "white")
        draw = ImageDraw.Draw(img, "RGBA")  # RGBA: the membranes' fills blend as in the GIF
        w, h = size
        ppm = w / (2 * CLOSE_UP_M)

        def px(p: np.ndarray) -> list[tuple[float, float]]:
            return [(float(0.5 * w + x * ppm), float(0.5 * h - y * ppm)) for x, y in np.atleast_2d(p)]

        ref = CLOSE_UP_M * np.array([math.cos(pitch_ref), math.sin(pitch_ref)])  # nose-up pitch tilts x towards h
        for s in np.linspace(-1.0, 1.0, 16, endpoint=False):  # dashes
            draw.line(px(np.stack((s * ref, (s + 1 / 16) * ref))), fill=(128, 128, 128), width=_SS)
        draw.polygon(px(far), fill=(*_COLOR, 77), outline=_COLOR)  # the left wing, away from the viewer (y < 0)
        for j, seg in enumerate(arms):
            draw.line(px(seg), fill=_INK, width=(3 if j == 4 else 1) * _SS)
        draw.polygon(px(near), fill=(*_COLOR, 153), outline=_COLOR)
        draw.text((0.5 * w, 2 * _SS), "close-up, true scale", fill=_GREY, font=self.small, anchor="ma")
        return img


class SideViewFrames(Sequence):
    """The frames of a `render()` call, one per env, each drawn when read (module docstring)."""

    def __init__(self, view: SideView, version: int) -> None:
        self._view, self._version = view, version

    def __len__(self) -> int:
        return self._view.env.num_envs

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"env index {i} out of range for {n} envs")
        if self._version != self._view.version:
            raise RuntimeError("these frames are from before the last step or reset; call render() again")
        return self._view.draw(i % n)


def _panel(force_ref: np.ndarray, step_at_b: int, num_steps: int, dt_s: float, g: float,
           geometry: WingGeometry) -> _Panel:
    """The track panel for one reference: x from 0 to where a drone would be at the end had it never braked
    (x'' = g F_x,ref / (m g) until B, then v_B held: the flight stays inside), padded for the magnified drone."""
    accel = g * force_ref[:num_steps]
    accel[step_at_b:] = 0.0
    x_end = float(np.sum(np.cumsum(accel) * dt_s) * dt_s)  # semi-implicit Euler, as the simulator
    span = max(x_end, 1.0)
    scale = max(1.0, DRONE_FRACTION * span / geometry.envelope_m[0])
    pad = 0.6 * scale * geometry.envelope_m[0]
    return _Panel(x_lo_m=-pad, x_hi_m=span + pad, scale=scale)
