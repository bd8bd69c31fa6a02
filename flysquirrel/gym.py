"""The gymnasium face of the task: what `gymnasium.make("FlySquirrel-v0")` and `make_vec` build, and its side view.

    gymnasium.make("FlySquirrel-v0", render_mode="rgb_array")            -> SideViewEnv (one drone, numpy)
    gymnasium.make_vec("FlySquirrel-v0", num_envs=N, render_mode=...)    -> SideViewVecEnv (N drones, torch)

`import flysquirrel` registers the id (flysquirrel/__init__.py); `gymnasium.make("flysquirrel:FlySquirrel-v0")`
imports the package itself first. Both classes are the package's envs (`env.FlySquirrelEnv`, `env.FlySquirrelVecEnv`)
plus `render_mode="rgb_array"`; keyword arguments other than cfg, flight, seed and render_mode replace fields of
the EnvConfig, e.g. `gymnasium.make("FlySquirrel-v0", durations_s=(2.3,), randomize_coefs=False)`;
`gymnasium.make("FlySquirrel-v0", wings="differential")` commands each wing (action Box of shape (2,); the side
view draws each membrane at its own opening).

The frame is the side view of the GIF (`plots/animation.py`: the same projection, membrane polygons and arms),
FRAME_HEIGHT x FRAME_WIDTH RGB uint8, drawn with Pillow at twice the size and averaged down (anti-aliasing);
no matplotlib figure per step (15-30 ms a frame on the shared 2-core CPU, where one step of one drone takes 5-10 ms):
    header     time, forward speed, wing opening and membrane area of both wings
    left       the track so far (x forward, altitude h = -z up), the drone magnified on it, states A-D once passed;
               the panel spans where the drone would be at the end had it never braked (fixed per reference)
    right      a close-up at true scale that follows the drone: far (left) wing, arms, near (right) wing,
               the reference pitch dashed
After an episode ends the frame shows its last state until the next step (SAME_STEP autoreset has already
started the next episode; a video should end on the finished flight, not on the hover of the next one).

The vector env's `render()` follows gymnasium's vector contract, one frame per env, but draws lazily:
it returns `SideViewFrames`, a sequence whose frame i is drawn when read (`frames[0]` costs one frame, also at
N = 4096); the frames describe the state at the `render()` call and refuse to be read after the next step.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Sequence

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from PIL import Image, ImageDraw, ImageFont
from torch import Tensor

from flysquirrel import paper
from flysquirrel.config import EnvConfig, FlightConfig, WingGeometry
from flysquirrel.env import FlySquirrelEnv, FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.plots.animation import CLOSE_UP_M, DRONE_FRACTION, _arms_b, _body_to_world, _membrane_b, _project
from flysquirrel.sim.flight import FlightModel, FlightState, reference_at
from flysquirrel.sim.wing import polygon_area_centroid

RENDER_MODES = ("rgb_array",)
FRAME_WIDTH, FRAME_HEIGHT = 480, 288
"""Frame size, pixels (both multiples of 16, as video encoders want)."""
_SS = 2  # supersampling: drawn at 2x, then downsampled (Pillow draws polygons without anti-aliasing)
_HEADER, _CLOSE_W = 22, 180  # header height and close-up width, pixels of the final frame
_COLOR, _GREY, _INK = (31, 119, 180), (190, 190, 190), (20, 20, 20)


def env_config(cfg: EnvConfig, fields: dict) -> EnvConfig:
    """`cfg` with the given EnvConfig fields replaced; a ConfigError naming the field otherwise."""
    names = [f.name for f in dataclasses.fields(EnvConfig)]
    for key in fields:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown FlySquirrel-v0 argument {key!r}; {hint}pass cfg, flight, seed, render_mode "
                              f"or an EnvConfig field ({', '.join(names)})")
    return dataclasses.replace(cfg, **fields)


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None "
                          "(gymnasium.make wraps it for 'human' and 'rgb_array_list')")


class SideViewVecEnv(FlySquirrelVecEnv):
    """`FlySquirrelVecEnv` (torch tensors, SAME_STEP autoreset) with `render_mode="rgb_array"`: the side view
    of every env, drawn lazily (module docstring). `gymnasium.make_vec("FlySquirrel-v0")` builds it."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": list(RENDER_MODES),
                "render_fps": paper.CONTROL_HZ}

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(),
        flight: FlightConfig = FlightConfig(),
        *,
        seed: int = 0,
        render_mode: str | None = None,
        model: FlightModel | None = None,
        compile: bool = False,
        **fields,
    ) -> None:
        _check_render_mode(render_mode)
        super().__init__(env_config(cfg, fields), flight, model=model, seed=seed, compile=compile)
        self.render_mode = render_mode
        # one frame per control step plays in real time
        self.metadata = {**type(self).metadata, "render_fps": flight.sim.control_hz}
        self.view = SideView(self) if render_mode is not None else None
        """The drawing (None without a render_mode)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Tensor, dict]:
        obs, info = super().reset(seed=seed, options=options)
        if self.view is not None:
            self.view.record(self.fs)
        return obs, info

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        out = super().step(actions)
        if self.view is not None:  # the finished envs are drawn at their last state until the next step
            info = out[4]
            self.view.record(info["final_info"]["flight_state"] if "final_info" in info else self.fs)
        return out

    def render(self) -> SideViewFrames | None:
        """One (FRAME_HEIGHT, FRAME_WIDTH, 3) uint8 frame per env, drawn when read; None without a render_mode."""
        return None if self.view is None else self.view.frames()


class SideViewEnv(FlySquirrelEnv):
    """`FlySquirrelEnv` (one drone, numpy, passes `check_env`) with `render_mode="rgb_array"`.
    `gymnasium.make("FlySquirrel-v0")` builds it."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": paper.CONTROL_HZ}

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(num_envs=1),
        flight: FlightConfig = FlightConfig(),
        *,
        seed: int = 0,
        render_mode: str | None = None,
        **fields,
    ) -> None:
        _check_render_mode(render_mode)
        super().__init__(env_config(cfg, fields), flight, seed=seed)
        # FlySquirrelEnv steps self.vec; the drawing one reuses the model it built (the references)
        self.vec = SideViewVecEnv(self.vec.cfg, flight, seed=seed, render_mode=render_mode, model=self.vec.model)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": flight.sim.control_hz}

    def render(self) -> np.ndarray | None:
        """The (FRAME_HEIGHT, FRAME_WIDTH, 3) uint8 side view of the current state; None without a render_mode."""
        frames = self.vec.render()
        return None if frames is None else frames[0]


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
        track = _project(self.track_w[i, : step + 1].double().cpu().numpy())  # (k + 1, 2) screen m
        panel = self.panels[d]
        # the GIF's geometry (plots/animation.py): membranes at the actual opening, arms, oblique projection
        left_b = _membrane_b(self.geometry, np.array([opening_l]))  # (1, 10, 3)
        right_own = left_b if opening.dim() == 0 else _membrane_b(self.geometry, np.array([opening_r]))
        right_b = right_own * np.array([1.0, -1.0, 1.0])  # the right wing: the left one mirrored at its opening
        arms_b = _arms_b(self.geometry).reshape(1, 10, 3)
        area_m2, _ = polygon_area_centroid(torch.as_tensor(left_b[..., :2]))
        area_r_m2, _ = polygon_area_centroid(torch.as_tensor(right_own[..., :2]))
        centred = np.zeros((1, 3))
        far, near = (_project(_body_to_world(b, quat, centred, 1.0))[0] for b in (left_b, right_b))  # (10, 2)
        arms = _project(_body_to_world(arms_b, quat, centred, 1.0))[0].reshape(5, 2, 2)
        arms_track = _project(_body_to_world(arms_b, quat, pos, panel.scale))[0].reshape(5, 2, 2)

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
