"""The wing task as rsl_rl sees it: `FlySquirrelVecEnv` behind rsl_rl's `VecEnv`, with the action wrapper.

PPO samples, stores and scores only the pre-squash residual a_aux (N, 1); this wrapper turns it into the
wing command once per step:
    residual  a_t = clip(a_dec + c_aux tanh(a_aux), 0, 1), a_dec = frozen base (inference mode, batched)
    naive     a_t = sigmoid(a_aux)
so the log-prob ratio PPO computes is exact (no squashing Jacobian, nothing stochastic outside the
Gaussian) and no minibatch re-runs the transformer.

Episodes all start together after a reset; `stagger()` desynchronizes them once at the start (each env
is reset at its own random step of a warm-up episode), so every 12-step rollout mixes all phases of
the manoeuvre instead of the whole batch seeing the same 0.05 s of it.
"""

from __future__ import annotations

import time

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict
from torch import Tensor

from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.learn.policy import compose_naive, compose_residual
from flysquirrel.learn.vae import TransformerVae
from flysquirrel.tasks.brake import STATE_DIM, TERMS

EPISODE_KEYS = ("v_B", "v_E", "decreased_velocity", "return", "mean_action_accel")


def check_layout(policy, env: FlySquirrelVecEnv, what: str = "this policy") -> None:
    """ConfigError (one line) unless the policy reads the env's observation: its `history` states (the policy
    file's), each at least the paper's 12 values (a base reads the first 12 of each state)."""
    history = getattr(policy, "history", None)
    if history is not None and int(history) != env.history:
        raise ConfigError(f"{what} reads {history} states per observation but the env stacks {env.history} "
                          f"(EnvConfig.history); set history={history} or train a policy with history={env.history}")


class WingTaskEnv(VecEnv):
    """rsl_rl VecEnv over the batched drone env; observation group "policy" (N, 36), or (N, 45) on the
    maneuver family with the reference observed (env.state_dim 15)."""

    def __init__(
        self, env: FlySquirrelVecEnv, *, mode: str, base: TransformerVae | None = None, c_aux: float = 0.75,
        penalty_on: str = "executed",
    ) -> None:
        if env.cfg.autoreset != "same-step":  # (it reads SAME_STEP's info["final_info"])
            raise ConfigError(f"the PPO task needs autoreset='same-step', got {env.cfg.autoreset!r}")
        if mode == "residual" and base is None:
            raise ValueError("residual mode needs a base policy")
        if penalty_on not in ("executed", "mean"):
            raise ValueError(f"penalty_on must be 'executed' or 'mean', got {penalty_on!r}")
        if base is not None:
            check_layout(base, env, "the base policy")
        self.env, self.mode, self.base, self.c_aux = env, mode, base, float(c_aux)
        self.penalty_on = penalty_on
        self.num_envs = env.num_envs
        self.num_actions = 1
        self.device = env.device
        self.max_episode_length = int(env.model.num_steps.max())
        self.cfg = {"env": repr(env.cfg)}
        n = self.num_envs
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self._obs, _ = env.reset()
        self._return = torch.zeros(n, device=self.device)
        self._accel_sum = torch.zeros(n, device=self.device)
        self._prev_mean_wing = torch.zeros(n, device=self.device)  # penalty_on="mean": a-bar_{t-1}
        self.finished: dict[str, list[Tensor]] = {k: [] for k in EPISODE_KEYS}
        self.term_sums = self._zero_terms()  # on the device; read once per iteration (pop_term_means)
        self.base_time_s = 0.0  # wall time spent in the frozen base (benchmarks)
        self.env_time_s = 0.0

    # ------------------------------------------------------------------ rsl_rl VecEnv API

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": self._obs}, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: Tensor, mean_actions: Tensor | None = None) -> tuple[TensorDict, Tensor, Tensor, dict]:
        """One step with the sampled residual `actions` (N, 1); with penalty_on="mean" the action-rate term of
        the reward is -0.275 |a-bar_t - a-bar_{t-1}| of the deterministic command a-bar (from `mean_actions`)
        instead of the executed one's, so the exploration noise costs no penalty."""
        base_action = self.base_action(self._obs) if self.mode == "residual" else None
        wing = self._compose(actions.reshape(self.num_envs), base_action)
        mean_wing = None
        if self.penalty_on == "mean" and mean_actions is not None:
            mean_wing = self._compose(mean_actions.reshape(self.num_envs), base_action)
        t0 = time.perf_counter()
        step_before = self.env.fs.step
        step_at_b = self.env.model.step_at_b[self.env.fs.dur_idx]
        obs, reward, term, trunc, info = self.env.step(wing)
        self.env_time_s += time.perf_counter() - t0
        for k, v in info["reward_terms"].items():
            self.term_sums[k] += v.sum()
        self._return += reward  # the paper's return of the executed actions (what the logs and curves show)
        self._accel_sum += wing * (step_before < step_at_b)
        self.episode_length_buf += 1
        done = term | trunc
        if mean_wing is not None:
            mean_rate = -self.env.cfg.reward.action_rate * (mean_wing - self._prev_mean_wing).abs()
            reward = reward - info["reward_terms"]["action_rate"] + mean_rate
            self._prev_mean_wing = torch.where(done, torch.zeros_like(mean_wing), mean_wing)
        extras: dict = {"time_outs": trunc}
        if "final_info" in info:
            ended = info["final_info"]["_flysquirrel"]
            for k in ("v_B", "v_E", "decreased_velocity"):
                self.finished[k].append(info["final_info"]["flysquirrel"][k][ended])
            self.finished["return"].append(self._return[ended])
            self.finished["mean_action_accel"].append((self._accel_sum / step_at_b.to(self._accel_sum.dtype))[ended])
            self._clear_episode(ended)
            final = info["final_obs"]
            extras["final_obs"] = TensorDict({"policy": final}, batch_size=[self.num_envs], device=self.device)
        self._obs = obs
        return self.get_observations(), reward, done.to(torch.long), extras

    # ------------------------------------------------------------------ the action wrapper

    def compose(self, raw: Tensor, obs: Tensor) -> Tensor:
        """Pre-squash residual (N,) and the observation (N, 36) -> wing command (N,) in [0, 1]."""
        return self._compose(raw, self.base_action(obs) if self.mode == "residual" else None)

    def _compose(self, raw: Tensor, base_action: Tensor | None) -> Tensor:
        if base_action is None:
            return compose_naive(raw)
        return compose_residual(base_action, raw, self.c_aux)

    def base_action(self, obs: Tensor) -> Tensor:
        """The frozen base's a_dec (N,) for the observation (N, 3 state_dim), once per step (its time in
        base_time_s). The base reads the paper's 12 values of each state (the first; tasks.family.MANEUVER_NAMES
        follow)."""
        t0 = time.perf_counter()
        with torch.inference_mode():
            action = self.base.act(obs.reshape(self.num_envs, self.env.history, -1)[..., :STATE_DIM])
        self.base_time_s += time.perf_counter() - t0
        return action

    # ------------------------------------------------------------------ bookkeeping

    def stagger(self, generator: torch.Generator) -> None:
        """Desynchronize the episodes: fly one warm-up episode with zero residual (the base alone, or
        a = 0.5 for naive) and reset env i at its own random step, so the phases are spread uniformly."""
        n, steps = self.num_envs, self.max_episode_length
        reset_at = torch.randint(0, steps, (n,), generator=generator, device=self.device)
        zero = torch.zeros(n, device=self.device)
        for k in range(steps):
            self.step(zero)
            mask = reset_at == k
            if bool(mask.any()):
                self._obs = self.env.reset_envs(mask)
                self._clear_episode(mask)
        self.pop_finished()
        self.term_sums = self._zero_terms()

    def pop_finished(self) -> dict[str, Tensor]:
        """Per-episode stats of the episodes finished since the last call (concatenated)."""
        out = {k: torch.cat(v) if v else torch.zeros(0, device=self.device) for k, v in self.finished.items()}
        self.finished = {k: [] for k in EPISODE_KEYS}
        return out

    def pop_term_means(self, transitions: int) -> dict[str, float]:
        """Each reward term's mean per transition since the last call (one host read for all terms)."""
        names = list(self.term_sums)
        sums = torch.stack([self.term_sums[k] for k in names]).tolist()
        self.term_sums = self._zero_terms()
        return {k: s / transitions for k, s in zip(names, sums, strict=True)}

    def _zero_terms(self) -> dict[str, Tensor]:
        return {k: torch.zeros((), dtype=torch.float64, device=self.device) for k in TERMS}

    def _clear_episode(self, mask: Tensor) -> None:
        """Per-episode accumulators back to zero for the envs starting a new episode."""
        self._return = torch.where(mask, 0.0, self._return)
        self._accel_sum = torch.where(mask, 0.0, self._accel_sum)
        self._prev_mean_wing = torch.where(mask, 0.0, self._prev_mean_wing)
        self.episode_length_buf = torch.where(mask, 0, self.episode_length_buf)

    def state_dict(self) -> dict:
        """Everything that decides the next steps (for an exact resume): the drones' and ours."""
        return {
            "env": self.env.state_dict(),
            "obs": self._obs,
            "return": self._return,
            "accel_sum": self._accel_sum,
            "prev_mean_wing": self._prev_mean_wing,
            "episode_length_buf": self.episode_length_buf,
        }

    def load_state_dict(self, state: dict) -> None:
        self.env.load_state_dict(state["env"])
        self._obs, self._return, self._accel_sum = state["obs"], state["return"], state["accel_sum"]
        self._prev_mean_wing = state["prev_mean_wing"]
        self.episode_length_buf = state["episode_length_buf"]
