"""Motors, servos and battery inside one control period, with the commands held (zero-order hold).

The controller and the policy run at 240 Hz; their commands stay constant over the control period
[t_n, t_n + H]. The actuators then follow known curves inside the period, so the integrators evaluate
them exactly at any instant (t = offset from t_n) instead of holding one value over a substep:

- motor (first-order lag on the static thrust, i.e. on the rotor speed the ESC sets):
      f(t) = f_tgt + (f_n - f_tgt) exp(-t / tau),   f_tgt = min(f_cmd, f_max) * battery scale
  and its mean over a substep [a, b]: f_tgt + (f_n - f_tgt) tau / (b - a) (e^{-a/tau} - e^{-b/tau}).
- servo (rate limit r towards the delayed target, SPEC §2): piecewise linear,
      o(t) = o_n + clamp(d, -r t, r t),   d = target - o_n,
  its integral G(t) = int_0^t clamp(d, -r s, r s) ds = c t - c |c| / (2 r), c = clamp(d, -r t, r t).
- battery sag (off by default): the thrust a throttle gives scales with the pack voltage squared
  (f ~ Omega^2 ~ V^2), and the open-circuit voltage falls about linearly with the charge drawn over the
  mid range of a LiPo, so   scale = 1 - k_sag E,   E = energy drawn in the flight (J),
      dE/dt = sum_i f_i^1.5 / (sqrt(2 rho A) eta)   (ideal induced power in hover / efficiency),
  integrated once per control period (it changes by ~1e-6 per period).

The lag factors e^{-t_j / tau} and the servo travel r t_j on the substep grid t_j = j h / 2 are
computed once (`DynamicsParams`); the functions below index them by j (or the substep i).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.sim.rotation import as_column, stack_last

# Floor on the battery scale: below half the thrust the pack would be empty long before (model limit)
_BATTERY_SCALE_FLOOR = 0.5


@dataclass(frozen=True)
class ActuatorPath:
    """What the actuators do over one control period (module docstring); shapes (N, 4) and (N,)."""

    thrust0_n: Tensor  # (N, 4) N, static thrust at the start of the period
    thrust_target_n: Tensor  # (N, 4) N, value the lag tends to (command, ceiling and sag applied)
    opening0: Tensor  # (N,) opening at the start of the period; (N, 2) = (left, right) for two wings
    opening_delta: Tensor  # (N,) or (N, 2) delayed servo target - opening0


def thrust_at(path: ActuatorPath, j: int, *, params) -> Tensor:
    """Static thrust (N, 4) N at t_j = j h / 2 into the period (exact lag)."""
    return path.thrust_target_n + (path.thrust0_n - path.thrust_target_n) * params.lag_decay[j]


def thrust_mean(path: ActuatorPath, i: int, *, params) -> Tensor:
    """Mean static thrust (N, 4) N over substep i (exact: the impulse of the lagged thrust)."""
    return path.thrust_target_n + (path.thrust0_n - path.thrust_target_n) * params.lag_mean[i]


def opening_at(path: ActuatorPath, j: int, *, params) -> Tensor:
    """Wing opening (N,) at t_j = j h / 2 into the period (rate-limited, piecewise linear)."""
    travel = params.servo_travel[j]
    return path.opening0 + torch.clamp(path.opening_delta, -travel, travel)


def opening_mean(path: ActuatorPath, i: int, *, params) -> Tensor:
    """Mean opening (N,) over substep i: o_n + (G(t_2i+2) - G(t_2i)) / h (module docstring)."""

    def integral(j: int) -> Tensor:  # G(t_j) (t_j in s)
        travel = params.servo_travel[j]
        c = torch.clamp(path.opening_delta, -travel, travel)
        return c * (0.5 * j * params.physics_dt_s) - c * c.abs() * params.servo_half_inv_rate

    g_hi = integral(2 * i + 2)
    g = g_hi if i == 0 else g_hi - integral(2 * i)  # G(0) = 0
    return path.opening0 + g / params.physics_dt_s


def battery_scale(energy_j: Tensor, *, sag_per_j: float) -> Tensor:
    """Thrust scale 1 - k E of the battery sag, (N,), floored at 0.5 (module docstring)."""
    return (1.0 - sag_per_j * energy_j).clamp_min(_BATTERY_SCALE_FLOOR)


def electrical_power_w(thrust_n: Tensor, *, coef: float) -> Tensor:
    """Electrical power (N,) W of the four rotors at static thrust (N, 4): c sum_i f_i^1.5."""
    f = thrust_n.clamp_min(0.0)
    return coef * (f * torch.sqrt(f)).sum(-1)


# ----------------------------------------------------------------------------- single steps (API, tests)


def motor_step(thrust_n: Tensor, thrust_cmd_n: Tensor, *, tau_s: float | Tensor, dt_s: float) -> Tensor:
    """First-order lag, exact for a command held over dt: f + (f_cmd - f)(1 - e^{-dt/tau})."""
    gain = -torch.expm1(-dt_s / torch.as_tensor(tau_s, dtype=thrust_n.dtype, device=thrust_n.device))
    return thrust_n + (thrust_cmd_n - thrust_n) * as_column(gain)


def servo_delay(cmd_queue: Tensor, wing_cmd: Tensor) -> tuple[Tensor, Tensor]:
    """The servo's delay line: (target, queue); the oldest command is the target now.

    One command (N,): queue (N, K), target (N,). Two wings' commands (N, 2) = (left, right), each servo its own
    delay line: queue (N, 2K) of (left, right) pairs, oldest pair first, target (N, 2).
    """
    if cmd_queue.shape[1] == 0:
        return wing_cmd, cmd_queue
    pending = cmd_queue.unbind(1)
    if wing_cmd.dim() == 1:
        return pending[0], stack_last(*pending[1:], wing_cmd)  # shift the delay line by one step
    return stack_last(pending[0], pending[1]), stack_last(*pending[2:], *wing_cmd.unbind(-1))  # by one pair


def servo_step(
    opening: Tensor, cmd_queue: Tensor, wing_cmd: Tensor, *, rate_per_s: float | Tensor, dt_s: float
) -> tuple[Tensor, Tensor]:
    """One control period of the servo: delay line, then rate limit. Returns (opening, queue) at its end.

    opening (N,) with wing_cmd (N,), or both (N, 2) for two servos (`servo_delay`'s queue layouts).

    A command blip shorter than the time the servo needs to travel is mostly filtered out
    (paper §IV-B: 'this fast action sequence can't be followed by our servo').
    """
    target, cmd_queue = servo_delay(cmd_queue, wing_cmd)
    max_step = rate_per_s * dt_s if opening.dim() == 1 else as_column(rate_per_s * dt_s)  # (N, 2): both servos
    return opening + torch.clamp(target - opening, -max_step, max_step), cmd_queue
