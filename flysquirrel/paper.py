"""The paper's numbers (Kang, Lee, Han, IROS 2023, arXiv 2504.09478), in one place.

Everything the package compares against or takes from the paper as a setting, never a simulated
result: the reference maneuver, the reward weights, the residual scales and Table III.
"""

from __future__ import annotations

DURATIONS_S: tuple[float, ...] = (2.0, 2.3, 2.6)
"""Reference durations T of phases 1-4, s (§IV-A)."""
ACCEL_PITCH_DEG = -40.0
"""Pitch at state A (peak acceleration), deg (§IV-A)."""
DECEL_PITCH_DEG = 70.0
"""Pitch at state C (peak deceleration), deg (§IV-A)."""
REST_S = 0.5
"""Rest after state D, s (§IV-A)."""
CONTROL_HZ = 240.0
"""Motion capture, control and policy rate, Hz (§III-B)."""
DEMO_FLIGHTS_PER_DURATION = 3
"""Human demonstrations per duration (§III-B): 9 flights, each augmented with 100 noisy copies."""
DEMO_COPIES = 100
"""Noisy copies per demonstration flight (§III-B): 9 + 900 = 909 trajectories."""

HISTORY = 3
"""States per observation: s_{t-2}, s_{t-1}, s_t (paper §III-B). The default of EnvConfig.history; code reads a
run's own from its env (`env.history`) or its policy file."""

REWARD_SPEED_AT_B = 5.0
"""Weight of v_B in the reward (§III-B: 5 v_B + 10 |v_B - v_E| - 0.275 sum |a_t - a_{t-1}|)."""
REWARD_SPEED_DECREASE = 10.0
"""Weight of |v_B - v_E|."""
REWARD_ACTION_RATE = 0.275
"""Penalty on |a_t - a_{t-1}| per step."""

C_AUX: dict[float, float] = {2.0: 0.75, 2.3: 0.75, 2.6: 1.0}
"""Residual scale c_aux in a = clip(a_dec + c_aux tanh(a_aux), 0, 1), per duration (appendix)."""

TABLE3_NOMINAL_M_S: tuple[float, ...] = (2.6564, 3.7581, 4.8040)
"""Table III, v_B - v_E in m/s of the nominal drone (wings always folded), real flights, T = 2.0/2.3/2.6 s."""
TABLE3_RESIDUAL_M_S: tuple[float, ...] = (2.6981, 3.8171, 4.9526)
"""Table III, v_B - v_E in m/s of residual RL (the proposed method), real flights replaying the wing
sequence computed in simulation (open loop)."""


def table3(duration_s: float) -> tuple[float, float]:
    """(nominal, residual) of Table III for one of the paper's durations, m/s."""
    i = DURATIONS_S.index(round(float(duration_s), 3))
    return TABLE3_NOMINAL_M_S[i], TABLE3_RESIDUAL_M_S[i]
