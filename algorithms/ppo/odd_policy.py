"""An SB3 actor-critic whose actor is odd by construction: ``mu(-s) = -mu(s)``.

The lateral MDP is mirror-symmetric: negate every signal and the dynamics, the reward and
the lane-change distribution are unchanged, so an optimal policy is odd. A plain MLP learns
that only approximately, and its error at the zero state (a small bias) integrates into
drift, because the action is a rate. This policy builds the symmetry in while it learns,
instead of imposing it afterwards on a network that did not know about it:

    mean(s) = W2 (h(s) - h(-s)) / 2            (action_net without bias)

with ``h`` the paper's 2 x 64 ReLU actor net. It is still that net (same layers, same
ReLU, same initialisation); each evaluation runs it on ``s`` and ``-s`` in one batch. The
critic is SB3's own. Training with it: ``mcabench train ppo --odd-actor``. The numpy
export records ``"actor": "odd"`` and :class:`~.policy.NumpyPolicy` evaluates the same
formula.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor


class OddActorExtractor(MlpExtractor):
    """SB3's separate actor and critic MLPs, the actor latent made odd in the features."""

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        # One pass over [s; -s]: half the per-call overhead of two passes.
        pos, neg = self.policy_net(torch.cat((features, -features))).chunk(2)
        return 0.5 * (pos - neg)


class OddActorCriticPolicy(ActorCriticPolicy):
    """``MlpPolicy`` with :class:`OddActorExtractor` and a bias-free action head."""

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = OddActorExtractor(
            self.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        # A bias would be an even term; SB3 initialises it to zero, so only freeze it.
        bias: torch.Tensor = self.action_net.bias  # type: ignore[assignment]
        with torch.no_grad():
            bias.zero_()
        bias.requires_grad_(False)
