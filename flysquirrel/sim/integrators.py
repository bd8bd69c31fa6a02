"""Integrators of the rigid body over one control period, with the exact actuator curves inside it.

State x = (p_w, v_w, q_wb, w_b); inputs u(t) = (static thrust f(t), opening o(t)) follow their exact
curves over the period (`actuators.py`), so no scheme holds an input that is really moving. Each
scheme takes `substeps` steps of h = H / substeps:

- 'rk4' (the reference): classic RK4 on (p, v, q, w), the inputs evaluated at each stage's instant
  (t, t + h/2, t + h), q renormalized at the end. Fourth order within the period.
- 'euler': semi-implicit (symplectic) Euler as MuJoCo's, with the substep's mean thrust and mean
  opening (the exact impulse of a lagging thrust): v += h a, w += h alpha, then p += h v_new and
  q <- q exp(h w_new). First order.
- 'midpoint': one force evaluation per substep, second order. The midpoint state is predicted without
  a second evaluation: the kinematics exactly from the current rates, the rates from the previous
  substep's accelerations (stored in the state; zero at rest, which is exact in equilibrium):
      v_m = v + h/2 a_prev,   w_m = w + h/2 alpha_prev,   q_m = q exp(h/2 (w + h/4 alpha_prev)),
      (a, alpha) = f(v_m, q_m, w_m, mean thrust, mean opening),
      v' = v + h a,   w' = w + h alpha,   p' = p + h (v + v')/2,   q' = q exp(h (w + w')/2).
  The predictor's error is O(h^2) in the midpoint state, so the step's local error stays O(h^3).
  Attitude updates use the fourth-order series of exp (`quat_exp_small`): no sin/cos in the step.

`PERIOD_STEPS` (one control period with the actuator curves, `dynamics.physics_step`), `SUBSTEPS` (one
step of a scheme, called by the period; compiled alone with `DynamicsParams(compile_substeps=True)`) and
`HELD_STEPS` (one step of the rigid body with the state's thrust and opening held, `rigid_body_step`) are
looked up by the parameters' integrator name. The schemes get the accelerations f(x, u) as an argument
(`accel`, dynamics.body_accel): this module imports nothing of dynamics, so the parameters, the dynamics and
the integrators form no import circle.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from flysquirrel.sim.actuators import ActuatorPath, opening_at, opening_mean, thrust_at, thrust_mean
from flysquirrel.sim.rotation import (
    quat_exp_small,
    quat_integrate,
    quat_mul,
    quat_normalize,
    stack_last,
)

if TYPE_CHECKING:  # annotations only: the dynamics import this module
    from flysquirrel.sim.dynamics import VehicleState

Accel = Callable[..., tuple[Tensor, Tensor]]
"""accel(vel_w, quat_wb, ang_vel_b, thrust_n, opening, coef_scale, wind_w, params) -> (acc_w, ang_acc_b)."""


def _quat_dot(quat_wb: Tensor, ang_vel_b: Tensor) -> Tensor:
    """dq/dt = 1/2 q * (0, w_b)."""
    p, q, r = ang_vel_b.unbind(-1)
    return 0.5 * quat_mul(quat_wb, stack_last(torch.zeros_like(p), p, q, r))


# ----------------------------------------------------------------------------- one step of each scheme


def _euler_step(x, inputs, coef_scale, wind_w, h, *, params, accel: Accel):
    p, v, q, w = x
    acc_w, ang_acc_b = accel(v, q, w, *inputs, coef_scale, wind_w, params)
    v = v + h * acc_w
    w = w + h * ang_acc_b
    return p + h * v, v, quat_integrate(q, w, h), w


def _rk4_step(x, stage_inputs, coef_scale, wind_w, h, *, params, accel: Accel):
    """stage_inputs: (thrust, opening) at t, t + h/2 and t + h."""
    p, v, q, w = x
    u0, u_mid, u1 = stage_inputs
    half = 0.5 * h
    a1, al1 = accel(v, q, w, *u0, coef_scale, wind_w, params)
    qd1 = _quat_dot(q, w)
    v2, q2, w2 = v + half * a1, q + half * qd1, w + half * al1
    a2, al2 = accel(v2, q2, w2, *u_mid, coef_scale, wind_w, params)
    qd2 = _quat_dot(q2, w2)
    v3, q3, w3 = v + half * a2, q + half * qd2, w + half * al2
    a3, al3 = accel(v3, q3, w3, *u_mid, coef_scale, wind_w, params)
    qd3 = _quat_dot(q3, w3)
    v4, q4, w4 = v + h * a3, q + h * qd3, w + h * al3
    a4, al4 = accel(v4, q4, w4, *u1, coef_scale, wind_w, params)
    qd4 = _quat_dot(q4, w4)
    sixth = h / 6.0
    p_new = p + sixth * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    q_new = quat_normalize(q + sixth * (qd1 + 2.0 * qd2 + 2.0 * qd3 + qd4))
    w_new = w + sixth * (al1 + 2.0 * al2 + 2.0 * al3 + al4)
    return p_new, v_new, q_new, w_new


def _midpoint_step(x, acc_prev, inputs, coef_scale, wind_w, h, *, params, accel: Accel):
    """Returns the new (p, v, q, w) and this step's (acc_w, ang_acc_b) (module docstring)."""
    p, v, q, w = x
    a_prev, al_prev = acc_prev
    half = 0.5 * h
    v_mid = v + half * a_prev
    w_mid = w + half * al_prev
    q_mid = quat_mul(q, quat_exp_small((w + (0.5 * half) * al_prev) * half))  # attitude at t + h/2, O(h^3)
    acc_w, ang_acc_b = accel(v_mid, q_mid, w_mid, *inputs, coef_scale, wind_w, params)
    v_new = v + h * acc_w
    w_new = w + h * ang_acc_b
    p_new = p + half * (v + v_new)
    q_new = quat_normalize(quat_mul(q, quat_exp_small(half * (w + w_new))))
    return (p_new, v_new, q_new, w_new), (acc_w, ang_acc_b)


# ----------------------------------------------------------------------------- one control period


def _x(state: VehicleState):
    return state.pos_w, state.vel_w, state.quat_wb, state.ang_vel_b


def _period_end(state: VehicleState, x, path: ActuatorPath, params, **extra) -> VehicleState:
    p, v, q, w = x
    end = 2 * params.substeps
    return state.replace(
        pos_w=p,
        vel_w=v,
        quat_wb=q,
        ang_vel_b=w,
        thrust_n=thrust_at(path, end, params=params),
        wing_opening=opening_at(path, end, params=params),
        **extra,
    )


def _substep(params) -> tuple[Callable, float | Tensor]:
    """The scheme's substep and its h: the plain function, or with `compile_substeps` one compiled graph per
    parameters object (h a 0-dim tensor input, so one graph serves every substep count): an eager RK4
    reference with 16-32 substeps at N = 9 is per-op overhead bound (minutes)."""
    h = params.control_dt_s / params.substeps
    if not params.compile_substeps:
        return SUBSTEPS[params.integrator], h
    key = id(params)
    if key not in _COMPILED or _COMPILED[key][0] is not params:
        fn = torch.compile(SUBSTEPS[params.integrator], fullgraph=True, dynamic=False)
        _COMPILED[key] = (params, fn)  # params kept alive: its id is not reused while the entry exists
    return _COMPILED[key][1], torch.tensor(h, dtype=params.inertia_kg_m2.dtype, device=params.inertia_kg_m2.device)


_COMPILED: dict[int, tuple[object, Callable]] = {}


def period_euler(state: VehicleState, path: ActuatorPath, coef_scale: Tensor, wind_w: Tensor, *, params,
                 accel: Accel):
    x = _x(state)
    substep, h = _substep(params)
    for i in range(params.substeps):
        inputs = (thrust_mean(path, i, params=params), opening_mean(path, i, params=params))
        x = substep(x, inputs, coef_scale, wind_w, h, params=params, accel=accel)
    return _period_end(state, x, path, params)


def period_rk4(state: VehicleState, path: ActuatorPath, coef_scale: Tensor, wind_w: Tensor, *, params,
               accel: Accel):
    x = _x(state)
    substep, h = _substep(params)

    def inputs(j: int):
        return thrust_at(path, j, params=params), opening_at(path, j, params=params)

    u_start = inputs(0)
    for i in range(params.substeps):
        u_end = inputs(2 * i + 2)
        x = substep(x, (u_start, inputs(2 * i + 1), u_end), coef_scale, wind_w, h, params=params, accel=accel)
        u_start = u_end
    return _period_end(state, x, path, params)


def period_midpoint(state: VehicleState, path: ActuatorPath, coef_scale: Tensor, wind_w: Tensor, *, params,
                    accel: Accel):
    x, acc = _x(state), (state.acc_w, state.ang_acc_b)
    substep, h = _substep(params)
    for i in range(params.substeps):
        inputs = (thrust_mean(path, i, params=params), opening_mean(path, i, params=params))
        x, acc = substep(x, acc, inputs, coef_scale, wind_w, h, params=params, accel=accel)
    return _period_end(state, x, path, params, acc_w=acc[0], ang_acc_b=acc[1])


PERIOD_STEPS = {"midpoint": period_midpoint, "euler": period_euler, "rk4": period_rk4}
SUBSTEPS = {"midpoint": _midpoint_step, "euler": _euler_step, "rk4": _rk4_step}


# ----------------------------------------------------------------------------- held inputs (rigid_body_step)


def _held_euler(state: VehicleState, coef_scale, wind_w, *, params, dt_s: float, accel: Accel) -> VehicleState:
    x = _euler_step(_x(state), (state.thrust_n, state.wing_opening), coef_scale, wind_w, dt_s, params=params,
                    accel=accel)
    return state.replace(**dict(zip(("pos_w", "vel_w", "quat_wb", "ang_vel_b"), x, strict=True)))


def _held_rk4(state: VehicleState, coef_scale, wind_w, *, params, dt_s: float, accel: Accel) -> VehicleState:
    u = (state.thrust_n, state.wing_opening)
    x = _rk4_step(_x(state), (u, u, u), coef_scale, wind_w, dt_s, params=params, accel=accel)
    return state.replace(**dict(zip(("pos_w", "vel_w", "quat_wb", "ang_vel_b"), x, strict=True)))


def _held_midpoint(state: VehicleState, coef_scale, wind_w, *, params, dt_s: float, accel: Accel) -> VehicleState:
    x, (acc_w, ang_acc_b) = _midpoint_step(
        _x(state), (state.acc_w, state.ang_acc_b), (state.thrust_n, state.wing_opening), coef_scale, wind_w, dt_s,
        params=params, accel=accel,
    )
    p, v, q, w = x
    return state.replace(pos_w=p, vel_w=v, quat_wb=q, ang_vel_b=w, acc_w=acc_w, ang_acc_b=ang_acc_b)


HELD_STEPS = {"midpoint": _held_midpoint, "euler": _held_euler, "rk4": _held_rk4}
