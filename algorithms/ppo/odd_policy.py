"""SB3 actor-critics whose actor is odd by construction: ``mu(-s) = -mu(s)``.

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

A second construction needs no second pass (``--actor odd-tanh``,
:class:`OddTanhActorCriticPolicy`): the actor ``W2 tanh(W1 tanh(W0 s))`` with no biases
anywhere is odd because every layer is (linear maps and tanh are odd, and so is their
composition). It costs what SB3's plain MLP costs, one pass of an 8-64-64-2 net, where the
two-pass actor above evaluates its net on twice the rows. It is a different network
(tanh, no biases); the critic stays SB3's ReLU MLP with biases (the value is even, not odd).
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

    extractor_class: type[MlpExtractor] = OddActorExtractor

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = self.extractor_class(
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


class OddTanhActorExtractor(MlpExtractor):
    """SB3's separate MLPs with the actor net replaced by a bias-free tanh MLP of the same
    widths (odd in the features)."""

    def __init__(self, feature_dim: int, net_arch: Any, activation_fn: Any, device: Any) -> None:
        super().__init__(feature_dim, net_arch=net_arch, activation_fn=activation_fn, device=device)
        widths = net_arch["pi"] if isinstance(net_arch, dict) else net_arch
        layers: list[torch.nn.Module] = []
        last = feature_dim
        for width in widths:
            layers += [torch.nn.Linear(last, width, bias=False), torch.nn.Tanh()]
            last = width
        self.policy_net = torch.nn.Sequential(*layers).to(device)


class OddTanhActorCriticPolicy(OddActorCriticPolicy):
    """``MlpPolicy`` with :class:`OddTanhActorExtractor` and a bias-free action head: an odd
    actor in one pass."""

    extractor_class = OddTanhActorExtractor
