"""What a rollout worker acts with: the policy, the critic trunk and the V head of a learner,
as plain torch modules.

A worker needs π(a|s, z) to act and V(s, z) to choose a first skill and to log values; it
never trains, so it needs none of TorchRL's loss modules, the Q heads, the targets or the
optimiser. Building those (and importing TensorDict and TorchRL, about two seconds of a
worker's start) only to act, and swapping the policy's parameters into its module through a
TensorDict at every step, is what :class:`ActingNetworks` avoids. The learner publishes
:func:`acting_state_of` its state; a worker starts from the same function of its checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import torch

from boss.checkpoint import CheckpointError, load_checkpoint, trained_config
from boss.config import NetworkConfig, TrainedConfig
from boss.envs.scene import Scene, get_scene
from boss.models.networks import critic_head

# where TorchRL's IQL losses keep the acting networks' parameters (learner.iql): the policy
# inside its ProbabilisticActor's TensorDictModule, the V head inside its TensorDictModule
_POLICY = "actor_network_params.module.0.module."
_VALUE_HEAD = "value_network_params.module."


def acting_state_of(learner_state: dict) -> dict:
    """The acting networks' state (``policy``, ``critic_trunk`` and ``value_head`` module
    state dicts, and the update ``step``) from an :class:`~learner.iql.IQLLearner`'s
    ``state_dict()`` or a checkpoint's ``learner`` entry (its loss module's state: ``loss``)."""
    loss = learner_state["loss"]

    def under(prefix: str) -> dict:
        return {k[len(prefix):]: v for k, v in loss.items() if k.startswith(prefix)}

    return {"policy": under(_POLICY), "critic_trunk": dict(learner_state["critic_trunk"]),
            "value_head": under(_VALUE_HEAD), "step": int(learner_state["step"])}


class ActingNetworks:
    """π and V of a learner for acting, in evaluation mode on the CPU (dropout off). Build
    from a scene and its network settings (untrained) or with :meth:`from_checkpoint`; load
    what the learner publishes with :meth:`load_acting_state`."""

    def __init__(self, scene: Scene, network: NetworkConfig):
        self.obs_keys = tuple(scene.obs_keys)  # the order the networks take them
        self.shared_trunk = network.shared_trunk
        self.policy = scene.policy_network(network).eval()
        self.critic_trunk = scene.critic_trunk(network).eval()
        self.value_head = critic_head(self.critic_trunk.output_dim, 1, network.hidden,
                                      network.dropout).eval()
        self.step = 0

    @classmethod
    def from_checkpoint(cls, checkpoint: Path) -> tuple[ActingNetworks, TrainedConfig]:
        """The acting networks of ``checkpoint`` and its configuration."""
        payload = load_checkpoint(checkpoint)
        config = trained_config(payload, checkpoint)
        networks = cls(get_scene(config.scene), config.network)
        try:
            networks.load_acting_state(acting_state_of(payload["learner"]))
        except (KeyError, RuntimeError) as err:
            first = str(err).strip().splitlines()[0]
            raise CheckpointError(f"checkpoint {checkpoint} does not fit this boss ({first})"
                                  ) from None
        return networks, config

    def load_acting_state(self, state: dict) -> None:
        """Load :func:`acting_state_of` a learner (strictly: every parameter, nothing else)."""
        self.policy.load_state_dict(state["policy"])
        self.critic_trunk.load_state_dict(state["critic_trunk"])
        self.value_head.load_state_dict(state["value_head"])
        self.step = int(state["step"])

    @torch.no_grad()
    def policy_outputs(self, *inputs: torch.Tensor):
        """The policy network on ``inputs`` (the observation keys in order, then the
        language): discrete logits, or a DeltaGripper space's (loc, scale, gripper logits)."""
        if self.shared_trunk:
            inputs = (self.critic_trunk(*inputs),)
        return self.policy(*inputs)

    @torch.no_grad()
    def state_values(self, obs: dict[str, torch.Tensor], language: torch.Tensor
                     ) -> torch.Tensor:
        """V(s, z) for each row of ``obs`` (the observation keys) and ``language``: [B]."""
        features = self.critic_trunk(*(obs[k] for k in self.obs_keys), language)
        return self.value_head(features).squeeze(-1)
