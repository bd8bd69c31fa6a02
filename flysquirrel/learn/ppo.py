"""rsl_rl's PPO with the three things the paper's "default PPO" has and rsl_rl 5.5.1 lacks, each narrow.

1. Exact time-out bootstrapping. rsl_rl adds gamma V(s_t) to the reward of a timed-out step, the value
   of the state *before* the last action. We add gamma V(s_T) of the true final observation (the env's
   info["final_obs"]), which is what the return of a truncated episode is.
2. Value normalization (as rl_games' normalize_value, the Isaac-Gym-era default the paper's 4096 envs /
   minibatch 8192 / horizon 12 setup comes from). The critic predicts returns standardized with running
   statistics (rsl_rl's own EmpiricalNormalization); values are de-standardized for GAE and the value
   loss is computed in standardized units, so its scale does not depend on the reward weights.
3. A critic warm-up: for the first iterations only the critic learns (the actor's parameters are frozen),
   so the residual policy starts from the base with a value function that already knows the base's
   returns, instead of following advantages from a random critic.
"""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules import EmpiricalNormalization
from tensordict import TensorDict


class WingPPO(PPO):
    """PPO with exact time-out bootstrapping, value normalization and a critic warm-up."""

    def __init__(self, *args, value_normalization: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.value_normalization = value_normalization
        self.value_norm = EmpiricalNormalization(1, eps=1e-8).to(self.device)
        self.critic_only = False

    # ---- value (de)normalization
    def _denorm(self, v: torch.Tensor) -> torch.Tensor:
        if not self.value_normalization:
            return v
        return v * (self.value_norm._std + self.value_norm.eps) + self.value_norm._mean

    def _norm(self, v: torch.Tensor) -> torch.Tensor:
        if not self.value_normalization:
            return v
        return (v - self.value_norm._mean) / (self.value_norm._std + self.value_norm.eps)

    def act(self, obs: TensorDict) -> torch.Tensor:
        actions = super().act(obs)
        self.transition.values = self._denorm(self.transition.values)
        return actions

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        time_outs = extras.get("time_outs")
        extras = {k: v for k, v in extras.items() if k != "time_outs"}  # rsl_rl's V(s_t) approximation off
        if time_outs is not None and bool(time_outs.any()):
            final_values = self._denorm(self.critic(extras["final_obs"])).squeeze(-1)
            rewards = rewards + self.gamma * final_values * time_outs.to(rewards.dtype)
        super().process_env_step(obs, rewards, dones, extras)

    def compute_returns(self, obs: TensorDict) -> None:
        """GAE as rsl_rl computes it, on de-normalized values; then the return statistics are updated."""
        st = self.storage
        last_values = self._denorm(self.critic(obs).detach())
        advantage = 0
        for step in reversed(range(st.num_transitions_per_env)):
            next_values = last_values if step == st.num_transitions_per_env - 1 else st.values[step + 1]
            next_is_not_terminal = 1.0 - st.dones[step].float()
            delta = st.rewards[step] + next_is_not_terminal * self.gamma * next_values - st.values[step]
            advantage = delta + next_is_not_terminal * self.gamma * self.lam * advantage
            st.returns[step] = advantage + st.values[step]
        st.advantages = st.returns - st.values
        if not self.normalize_advantage_per_mini_batch:
            st.advantages = (st.advantages - st.advantages.mean()) / (st.advantages.std() + 1e-8)
        if self.value_normalization:
            self.value_norm.train()
            self.value_norm.update(st.returns.reshape(-1, 1))

    def update(self) -> dict[str, float]:
        st = self.storage
        # the value loss in standardized units (returns and the clipping anchor alike)
        st.values = self._norm(st.values)
        st.returns = self._norm(st.returns)
        self._raw_actor.requires_grad_(not self.critic_only)
        try:
            return super().update()
        finally:
            self._raw_actor.requires_grad_(True)

    def save(self) -> dict:
        out = super().save()
        out["value_norm_state_dict"] = self.value_norm.state_dict()
        return out

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        if "value_norm_state_dict" in loaded_dict:
            self.value_norm.load_state_dict(loaded_dict["value_norm_state_dict"])
        return super().load(loaded_dict, load_cfg, strict)
