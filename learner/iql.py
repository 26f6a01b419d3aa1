"""Implicit Q-Learning on TorchRL's losses, language-conditioned (the paper's §3.1).

The learner holds π(a|s,z), two Q heads and a V head on one shared critic trunk, and trains
them with :class:`torchrl.objectives.DiscreteIQLLoss` (household) or
:class:`torchrl.objectives.IQLLoss` (continuous control, for the Jaco kitchen). One update:

1. critic trunk features for s (with gradient) and s' (without);
2. the three TorchRL loss terms: Q regression to r + γ·V_target(s'), expectile regression of V
   towards min(Q_target), and advantage-weighted log-likelihood of the data action (the policy
   sees the critic features detached, so the actor loss never trains the critic);
3. one AdamW step over all parameters, then Polyak averaging of the target heads.

The interface is Acme-like: ``update(batch) -> metrics``, ``state_dict()``,
``load_state_dict()``, plus ``values(batch)`` for V(s, z) queries.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical, ProbabilisticActor, TanhNormal
from torchrl.objectives import DiscreteIQLLoss, IQLLoss, SoftUpdate

from boss.config import IQLConfig, NetworkConfig
from boss.envs.household.world import NUM_ACTIONS
from boss.models.networks import HouseholdEncoder, HouseholdPolicy, VectorEncoder, critic_head

OBS_KEYS = ("view", "held", "direction")
POLICY_IN_KEYS = (*OBS_KEYS, "language")


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; the update was not applied."""


@dataclass
class _Parts:
    policy: nn.Module
    critic_trunk: nn.Module
    loss: IQLLoss
    critic_in_keys: tuple[str, ...]


def household_encoder_kwargs(network: NetworkConfig) -> dict:
    return dict(view_size=network.view_size, history=network.history, hidden=network.hidden,
                channels=network.channels, language_hidden=network.language_hidden,
                dropout=network.dropout, stride=network.stride)


def _household_parts(network: NetworkConfig, iql: IQLConfig) -> _Parts:
    kwargs = household_encoder_kwargs(network)
    policy = HouseholdPolicy(NUM_ACTIONS, **kwargs)
    trunk = HouseholdEncoder(**kwargs)
    actor = ProbabilisticActor(
        TensorDictModule(policy, in_keys=list(POLICY_IN_KEYS), out_keys=["logits"]),
        in_keys={"logits": "logits", "mask": "action_mask"}, out_keys=["action"],
        distribution_class=MaskedCategorical)
    h = trunk.output_dim
    qvalue = TensorDictModule(critic_head(h, NUM_ACTIONS, network.hidden, network.dropout),
                              in_keys=["critic_features"], out_keys=["state_action_value"])
    value = TensorDictModule(critic_head(h, 1, network.hidden, network.dropout),
                             in_keys=["critic_features"], out_keys=["state_value"])
    loss = DiscreteIQLLoss(actor, qvalue, value, action_space="categorical", num_qvalue_nets=2,
                           loss_function=iql.q_loss, temperature=iql.beta,
                           expectile=iql.expectile)
    return _Parts(policy, trunk, loss, POLICY_IN_KEYS)


class _ContinuousPolicy(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, network: NetworkConfig):
        super().__init__()
        self.encoder = VectorEncoder(obs_dim, network.hidden, network.language_hidden,
                                     network.dropout)
        self.head = nn.Linear(self.encoder.output_dim, 2 * action_dim)

    def forward(self, observation, language, critic_features=None):
        # critic_features is ignored: it is an input key only because TorchRL's continuous
        # qvalue_loss keeps just the actor's input keys when it evaluates the Q network
        loc, log_scale = self.head(self.encoder(observation, language)).chunk(2, dim=-1)
        return loc, log_scale.clamp(-5.0, 2.0).exp()


class _ContinuousQ(nn.Module):
    """Q(s, a): the trunk's features concatenated with the action, through a LayerNorm head."""

    def __init__(self, feature_dim: int, action_dim: int, network: NetworkConfig):
        super().__init__()
        self.head = critic_head(feature_dim + action_dim, 1, network.hidden, network.dropout)

    def forward(self, features, action):
        return self.head(torch.cat([features, action], dim=-1))


def _continuous_parts(obs_dim: int, action_dim: int, network: NetworkConfig,
                      iql: IQLConfig) -> _Parts:
    policy = _ContinuousPolicy(obs_dim, action_dim, network)
    trunk = VectorEncoder(obs_dim, network.hidden, network.language_hidden, network.dropout)
    actor = ProbabilisticActor(
        TensorDictModule(policy, in_keys=["observation", "language", "critic_features"],
                         out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], out_keys=["action"], distribution_class=TanhNormal)
    qvalue = TensorDictModule(_ContinuousQ(trunk.output_dim, action_dim, network),
                              in_keys=["critic_features", "action"],
                              out_keys=["state_action_value"])
    value = TensorDictModule(critic_head(trunk.output_dim, 1, network.hidden, network.dropout),
                             in_keys=["critic_features"], out_keys=["state_value"])
    loss = IQLLoss(actor, qvalue, value, num_qvalue_nets=2, loss_function=iql.q_loss,
                   temperature=iql.beta, expectile=iql.expectile)
    return _Parts(policy, trunk, loss, ("observation", "language"))


class IQLLearner:
    """Language-conditioned IQL. Build with :meth:`household` or :meth:`continuous`."""

    def __init__(self, parts: _Parts, iql: IQLConfig):
        iql.validate()
        self.iql = iql
        self.policy = parts.policy
        self.critic_trunk = parts.critic_trunk
        self.loss = parts.loss
        self.critic_in_keys = parts.critic_in_keys
        self.loss.make_value_estimator(gamma=iql.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=iql.polyak)
        params = list(self.loss.parameters()) + list(self.critic_trunk.parameters())
        # fused: one kernel over all parameters instead of a loop of small ones (CPU too)
        self.optimizer = torch.optim.AdamW(params, lr=iql.lr, weight_decay=iql.weight_decay,
                                           fused=True)
        self.step = 0

    @classmethod
    def household(cls, network: NetworkConfig, iql: IQLConfig) -> IQLLearner:
        network.validate()
        return cls(_household_parts(network, iql), iql)

    @classmethod
    def continuous(cls, obs_dim: int, action_dim: int, network: NetworkConfig,
                   iql: IQLConfig) -> IQLLearner:
        network.validate()
        return cls(_continuous_parts(obs_dim, action_dim, network, iql), iql)

    # --- training ---------------------------------------------------------------------------

    def _critic_features(self, td: TensorDict, grad: bool) -> torch.Tensor:
        inputs = [td[k] for k in self.critic_in_keys]
        with torch.set_grad_enabled(grad):
            return self.critic_trunk(*inputs)

    def _with_features(self, batch: TensorDict) -> TensorDict:
        td = batch.clone(recurse=False)
        td["critic_features"] = self._critic_features(batch, grad=True)
        td["next", "critic_features"] = self._critic_features(batch["next"], grad=False)
        return td

    def losses(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """The three IQL loss terms on ``batch`` (differentiable)."""
        td = self._with_features(batch)
        q_loss, _ = self.loss.qvalue_loss(td)
        v_loss, _ = self.loss.value_loss(td)
        actor_td = td.clone(recurse=False)
        actor_td["critic_features"] = td["critic_features"].detach()
        actor_loss, _ = self.loss.actor_loss(actor_td)
        return {"loss_qvalue": q_loss, "loss_value": v_loss, "loss_actor": actor_loss}

    def update(self, batch: TensorDict) -> dict[str, float]:
        """One gradient step on ``batch``; returns the losses as floats."""
        self._mode(training=True)
        terms = self.losses(batch)
        total = terms["loss_qvalue"] + terms["loss_value"] + terms["loss_actor"]
        if not torch.isfinite(total):
            values = ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items())
            raise NonFiniteLossError(f"non-finite loss at update {self.step + 1} ({values})")
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        self.target_updater.step()
        self.step += 1
        return {k: v.item() for k, v in terms.items()}

    # --- queries ----------------------------------------------------------------------------

    def _mode(self, training: bool) -> None:
        """Dropout on for updates, off for queries. TorchRL's loss keeps its networks out of
        its module tree, so each one is switched explicitly."""
        for net in (self.loss.actor_network, self.loss.qvalue_network, self.loss.value_network,
                    self.critic_trunk):
            net.train(training)

    @torch.no_grad()
    def critic_stats(self, batch: TensorDict) -> dict[str, float]:
        """Mean V, mean min-Q of the data action, and advantage statistics on ``batch``."""
        self._mode(training=False)
        td = self._with_features(batch)
        with self.loss.value_network_params.to_module(self.loss.value_network):
            value = self.loss.value_network(td.clone(False))["state_value"].squeeze(-1)
        q = torch.stack([self._q(td, params) for params in self.loss.qvalue_network_params])
        chosen = q.min(0).values
        advantage = chosen - value
        return {"value_mean": value.mean().item(), "q_mean": chosen.mean().item(),
                "advantage_mean": advantage.mean().item(),
                "advantage_std": advantage.std().item(),
                "advantage_positive_fraction": (advantage > 0).float().mean().item()}

    def _q(self, td: TensorDict, params) -> torch.Tensor:
        with params.to_module(self.loss.qvalue_network):
            out = self.loss.qvalue_network(td.clone(False))["state_action_value"]
        if out.shape[-1] == 1:  # continuous: Q(s, a) already
            return out.squeeze(-1)
        return out.gather(-1, td["action"].long().unsqueeze(-1)).squeeze(-1)

    @torch.no_grad()
    def values(self, batch: TensorDict) -> torch.Tensor:
        """V(s, z) for each row of ``batch`` (observation keys and ``language``): [B]."""
        self._mode(training=False)
        td = TensorDict({"critic_features": self._critic_features(batch, grad=False)},
                        batch_size=batch.batch_size)
        with self.loss.value_network_params.to_module(self.loss.value_network):
            return self.loss.value_network(td)["state_value"].squeeze(-1)

    @torch.no_grad()
    def action_logits(self, view, held, direction, language) -> torch.Tensor:
        """Unmasked policy logits [B, num_actions] (evaluation mode, no dropout)."""
        self._mode(training=False)
        params = self.loss.actor_network_params
        with params.to_module(self.loss.actor_network):
            return self.policy(view, held, direction, language)

    # --- state ------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "critic_trunk": self.critic_trunk.state_dict(),
                "optimizer": self.optimizer.state_dict(), "step": self.step}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_trunk.load_state_dict(state["critic_trunk"])
        self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:  # this run's settings, not the saved ones
            group["lr"], group["weight_decay"] = self.iql.lr, self.iql.weight_decay
        self.step = int(state["step"])

    def acting_state(self) -> dict:
        """What a rollout worker needs to act and to query V: the networks, no optimiser."""
        return {"loss": self.loss.state_dict(), "critic_trunk": self.critic_trunk.state_dict(),
                "step": self.step}

    def load_acting_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.critic_trunk.load_state_dict(state["critic_trunk"])
        self.step = int(state["step"])

    def num_parameters(self) -> int:
        seen = {id(p): p for p in list(self.loss.parameters()) + list(
            self.critic_trunk.parameters())}
        return sum(p.numel() for p in seen.values())

