"""SB3 PPO with leaner update and rollout loops: the same algorithm, less time.

With the paper's settings, SB3's ``PPO.train()`` is about 85 % of a training's time: 10
epochs of 128 minibatches of 2,048 samples through two 2 x 64 MLPs, on one CPU thread. The
networks are small, so per-minibatch overhead, not arithmetic, is much of it. ``LeanPPO``
keeps SB3 for everything else (GAE, the buffer, the policy, saving and loading) and replaces
``train()`` by the same computation with less around it (a fifth to a quarter less time):

- the rollout buffer becomes torch tensors once per update, and each epoch gathers it in
  its shuffled order with one ``index_select`` per array, instead of a numpy gather and a
  tensor copy per minibatch;
- the Gaussian log-probability is written out, without ``torch.distributions`` objects;
  the entropy (state-independent for SB3's diagonal Gaussian) is only computed for the log
  and, when ``ent_coef`` is not zero, for the loss;
- the gradient norm is clipped with two ``torch._foreach`` calls instead of a Python loop
  over the parameters (the same formula as ``torch.nn.utils.clip_grad_norm_``).

The rollout (``collect_rollouts``) is SB3's loop with the same lean treatment, and gives
SB3's buffer to the last bit (a test checks it on the same seeds):

- the policy's forward pass writes out SB3's diagonal Gaussian (the sample, its
  log-probability) with the very torch operations ``torch.distributions.Normal`` runs, so
  the draws and the rounding are the same, without building a distribution object per step;
- the episode statistics and the time-limit bootstrap look at the finished environments
  only, instead of a Python loop over every environment's info at every step (an episode's
  info comes with its end, as SB3's ``Monitor`` gives it).

Everything that decides the result is SB3's: the shuffle (``np.random.permutation`` once
per epoch, as ``RolloutBuffer.get`` draws it), advantage normalisation per minibatch, the
clipped surrogate, the optional value clipping, the loss weights, the approximate-KL early
stop, Adam with SB3's settings. A test checks that one update gives SB3's parameters to
float32 rounding. ``mcabench train ppo --update sb3`` runs SB3's own ``train()`` instead.

Only what this project trains is supported: a ``Box`` action space with SB3's diagonal
Gaussian (no gSDE); anything else raises.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

_BUFFER_ARRAYS = ("observations", "actions", "values", "log_probs", "advantages", "returns")


class LeanPPO(PPO):
    """:class:`stable_baselines3.PPO` with :meth:`train` rewritten for small CPU networks."""

    def _check_supported(self) -> None:
        if not isinstance(self.action_space, spaces.Box):
            raise NotImplementedError("LeanPPO supports Box action spaces only")
        if self.use_sde or not isinstance(self.policy.action_dist, DiagGaussianDistribution):
            raise NotImplementedError("LeanPPO supports SB3's diagonal Gaussian policy only")
        if self.policy.squash_output:
            raise NotImplementedError("LeanPPO supports unsquashed actions only")

    def _rollout_forward(
        self, obs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``policy(obs)``: sampled actions, values and log-probabilities, SB3's to the bit.

        ``DiagGaussianDistribution`` builds ``Normal(mean, ones_like(mean) * exp(log_std))``,
        draws ``mean + empty(shape).normal_() * std`` (``Normal.rsample``) and sums
        ``Normal.log_prob`` over the action dimensions; the same operations on the same
        tensors, in the same order, give the same numbers and the same use of torch's
        generator.
        """
        policy = self.policy
        latent_pi, latent_vf = policy.mlp_extractor(policy.extract_features(obs))
        values = policy.value_net(latent_vf)
        mean = policy.action_net(latent_pi)
        std = torch.ones_like(mean) * policy.log_std.exp()
        actions = mean + torch.empty(mean.shape, dtype=mean.dtype).normal_() * std
        log_prob = (-((actions - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI).sum(dim=1)
        return actions, values, log_prob

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Fill ``rollout_buffer`` with ``n_rollout_steps`` steps of every environment
        (SB3's ``OnPolicyAlgorithm.collect_rollouts``, leaner)."""
        self._check_supported()
        assert self._last_obs is not None, "no previous observation: call learn()"
        policy = self.policy
        policy.set_training_mode(False)
        low, high = self.action_space.low, self.action_space.high  # type: ignore[attr-defined]
        rollout_buffer.reset()
        callback.on_rollout_start()
        n_steps = 0
        new_obs = dones = None
        while n_steps < n_rollout_steps:
            with torch.no_grad():
                actions_t, values, log_probs = self._rollout_forward(
                    torch.as_tensor(self._last_obs)
                )
            actions = actions_t.numpy()
            new_obs, rewards, dones, infos = env.step(np.clip(actions, low, high))
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            n_steps += 1
            for idx in np.flatnonzero(dones).tolist():
                info = infos[idx]
                # SB3's _update_info_buffer, on the finished environments only
                if info.get("episode") is not None:
                    self.ep_info_buffer.extend([info["episode"]])  # type: ignore[union-attr]
                if info.get("is_success") is not None:
                    self.ep_success_buffer.append(info["is_success"])  # type: ignore[union-attr]
                # a time limit is not a terminal state: bootstrap its value
                if info.get("terminal_observation") is not None and info.get(
                    "TimeLimit.truncated", False
                ):
                    terminal_obs = policy.obs_to_tensor(info["terminal_observation"])[0]
                    with torch.no_grad():
                        terminal_value = policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
        with torch.no_grad():
            values = policy.predict_values(torch.as_tensor(new_obs))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)  # type: ignore[arg-type]
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _buffer_tensors(self) -> list[torch.Tensor]:
        """The rollout buffer flattened over (step, env), as CPU tensors sharing its memory."""
        buf = self.rollout_buffer
        if not buf.generator_ready:  # what RolloutBuffer.get does before its first batch
            for name in _BUFFER_ARRAYS:
                buf.__dict__[name] = buf.swap_and_flatten(buf.__dict__[name])
            buf.generator_ready = True
        n = buf.buffer_size * buf.n_envs
        obs, actions, values, log_probs, advantages, returns = (
            np.asarray(getattr(buf, name), dtype=np.float32) for name in _BUFFER_ARRAYS
        )
        return [
            torch.from_numpy(obs.reshape(n, -1)),
            torch.from_numpy(actions.reshape(n, -1)),
            torch.from_numpy(values.reshape(n)),
            torch.from_numpy(log_probs.reshape(n)),
            torch.from_numpy(advantages.reshape(n)),
            torch.from_numpy(returns.reshape(n)),
        ]

    def train(self) -> None:
        """One PPO update on the rollout buffer (SB3's ``PPO.train``, leaner)."""
        self._check_supported()
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip_range = float(self.clip_range(self._current_progress_remaining))  # type: ignore[operator]
        clip_range_vf = (
            None
            if self.clip_range_vf is None
            else float(self.clip_range_vf(self._current_progress_remaining))  # type: ignore[operator]
        )
        data = self._buffer_tensors()
        n = data[0].shape[0]
        params = [p for p in policy.parameters() if p.requires_grad]
        log_std: torch.Tensor = policy.log_std

        pg_losses: list[torch.Tensor] = []
        value_losses: list[torch.Tensor] = []
        clip_fractions: list[torch.Tensor] = []
        approx_kl_divs: list[torch.Tensor] = []
        loss = torch.zeros(())
        continue_training = True
        for _epoch in range(self.n_epochs):
            approx_kl_divs = []
            # The same draw as RolloutBuffer.get, so the minibatches are SB3's.
            order = torch.from_numpy(np.random.permutation(n))  # noqa: NPY002 (SB3 uses it)
            obs_e, act_e, old_v_e, old_lp_e, adv_e, ret_e = (d.index_select(0, order) for d in data)
            for start in range(0, n, self.batch_size):
                mb = slice(start, start + self.batch_size)
                obs, actions, old_log_prob = obs_e[mb], act_e[mb], old_lp_e[mb]
                advantages, returns = adv_e[mb], ret_e[mb]

                latent_pi, latent_vf = policy.mlp_extractor(policy.extract_features(obs))
                mean = policy.action_net(latent_pi)
                values = policy.value_net(latent_vf).flatten()
                z = (actions - mean) * torch.exp(-log_std)
                log_prob = (-0.5 * z * z - log_std - _LOG_SQRT_2PI).sum(dim=1)

                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                log_ratio = log_prob - old_log_prob
                ratio = torch.exp(log_ratio)
                policy_loss = -torch.min(
                    advantages * ratio,
                    advantages * torch.clamp(ratio, 1 - clip_range, 1 + clip_range),
                ).mean()
                if clip_range_vf is None:
                    values_pred = values
                else:
                    old_values = old_v_e[mb]
                    values_pred = old_values + torch.clamp(
                        values - old_values, -clip_range_vf, clip_range_vf
                    )
                value_loss = F.mse_loss(returns, values_pred)
                loss = policy_loss + self.vf_coef * value_loss
                if self.ent_coef:
                    # SB3's entropy_loss = -mean(entropy); the entropy is the same in every row
                    loss = loss - self.ent_coef * (0.5 + _LOG_SQRT_2PI + log_std).sum()

                with torch.no_grad():
                    pg_losses.append(policy_loss.detach())
                    value_losses.append(value_loss.detach())
                    clip_fractions.append(((ratio - 1).abs() > clip_range).float().mean())
                    approx_kl = ((ratio - 1) - log_ratio).mean()
                    approx_kl_divs.append(approx_kl)
                if self.target_kl is not None and approx_kl.item() > 1.5 * self.target_kl:
                    continue_training = False
                    break

                policy.optimizer.zero_grad()
                loss.backward()
                _clip_grad_norm(params, self.max_grad_norm)
                policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        buf = self.rollout_buffer
        explained_var = explained_variance(buf.values.flatten(), buf.returns.flatten())
        entropy = float((0.5 + _LOG_SQRT_2PI + log_std.detach()).sum())
        self.logger.record("train/entropy_loss", -entropy)
        self.logger.record("train/policy_gradient_loss", _mean(pg_losses))
        self.logger.record("train/value_loss", _mean(value_losses))
        self.logger.record("train/approx_kl", _mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", _mean(clip_fractions))
        self.logger.record("train/loss", float(loss.detach()))
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/std", torch.exp(log_std.detach()).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)


def _clip_grad_norm(params: Sequence[torch.Tensor], max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_(params, max_norm)`` (2-norm) in two foreach calls.

    torch runs its foreach path on CUDA only and loops over the tensors in Python on CPU;
    the ``_foreach`` kernels themselves work on CPU tensors.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
    torch._foreach_mul_(grads, coef)


def _mean(values: list[torch.Tensor]) -> float:
    return float(torch.stack(values).mean()) if values else float("nan")


def lean_ppo_class(update: str) -> Any:
    """The PPO class of ``mcabench train ppo --update``: ``lean`` or ``sb3``."""
    if update == "lean":
        return LeanPPO
    if update == "sb3":
        return PPO
    raise ValueError(f"unknown update {update!r}: expected 'lean' or 'sb3'")
