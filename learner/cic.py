"""CIC's objective: the contrastive skill discriminator and the particle-entropy reward.

CIC (Laskin et al. 2022, "Contrastive Intrinsic Control") is the paper's unsupervised-RL
baseline (§4 Baselines; appendix "CIC Implementation"): it fine-tunes the policy pretrained on
the same primitive-skill dataset as BOSS, with skills z living in the sentence-embedding space
the policy is conditioned on. CIC has two parts, both here:

1. a discriminator that learns which skill produced a transition. A transition encoder
   g(s, s') = pred_net([state_net(s), state_net(s')]) and a skill projection h(z) map into the
   skill space; the contrastive (NCE) loss makes h(z_i) closest, in cosine, to g(s_i, s'_i)
   among the batch's transitions (:func:`contrastive_loss`);
2. the intrinsic reward: APT's particle-based entropy estimate, the log of the mean distance
   to the k nearest neighbours of an embedding within the batch
   (:func:`knn_intrinsic_reward`). As in CIC's reference code (``agent/cic.py``, ``update``:
   ``reward = compute_apt_reward(next_obs, next_obs)``) the policy is rewarded with this
   entropy term alone; the contrastive loss shapes the embedding the entropy is measured in.

Where it sits: plain PyTorch in the learner layer, with no scene, no replay and no Ray. It
takes observation features that the caller has already encoded: in ``boss bootstrap
--next-skill cic`` the learner's trainer (``learner/trainer.py``) encodes each batch with the
scene's skill-independent ``Scene.state_features``, calls :meth:`CICObjective.train_and_reward`
and hands IQL the batch with these rewards. The settings are :class:`boss.config.CICConfig`;
the skill prior :func:`~boss.cic_practice.sample_skills` lives with the rollouts that draw
from it. The interface is the learner's: ``update(...) -> metrics``, ``state_dict()``,
``load_state_dict()``, plus ``intrinsic_reward(...)`` for relabelling practice's rows.
"""

from __future__ import annotations

from dataclasses import asdict

import torch
import torch.nn.functional as F
from torch import nn

from boss.config import CICConfig
from boss.models.language import EMBEDDING_DIM


def _mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """CIC's three-layer MLP: Linear-ReLU-Linear-ReLU-Linear."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                         nn.ReLU(), nn.Linear(hidden, out_dim))


def _orthogonal_init(module: nn.Module) -> None:
    """The reference's ``utils.weight_init``: orthogonal weights, zero biases."""
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        nn.init.zeros_(module.bias)


class CICDiscriminator(nn.Module):
    """CIC's networks: the transition encoder g(s, s') and the skill projection h(z), both
    into the skill space. Shapes: features, next_features [B, feature_dim], skills
    [B, skill_dim] -> query h(z) [B, skill_dim], key g(s, s') [B, skill_dim].

    The inputs are observation feature vectors, already encoded, so the discriminator knows
    no scene: a flattened or pooled encoding of the observation, or a frozen encoder's output
    (the BOSS authors' CIC feeds its image encoder's 1024 features). They must not depend on
    the skill: the critic trunk of :mod:`boss.models.networks` is FiLM-conditioned on the
    language, so its features carry z and would let the discriminator read the skill off the
    state; run it on one fixed language (or use an unconditioned encoding) instead.

    As in the reference, one ``state_net`` embeds both s and s' (the reference also builds a
    ``next_state_net`` that ``forward`` never uses; it is left out here) and ``pred_net``
    reads their concatenation.
    """

    def __init__(self, feature_dim: int, skill_dim: int = EMBEDDING_DIM, hidden: int = 1024,
                 skill_projection: bool = True):
        super().__init__()
        if feature_dim < 1 or skill_dim < 1 or hidden < 1:
            raise ValueError(f"feature_dim, skill_dim and hidden must be at least 1, got "
                             f"{feature_dim}, {skill_dim} and {hidden}")
        self.feature_dim = feature_dim
        self.skill_dim = skill_dim
        self.state_net = _mlp(feature_dim, hidden, skill_dim)
        self.pred_net = _mlp(2 * skill_dim, hidden, skill_dim)
        self.skill_net = _mlp(skill_dim, hidden, skill_dim) if skill_projection else nn.Identity()
        self.apply(_orthogonal_init)

    def _check(self, name: str, x: torch.Tensor, dim: int) -> None:
        if x.dim() != 2 or x.shape[1] != dim:
            raise ValueError(f"{name} must be [B, {dim}], got {list(x.shape)}")

    def embed_state(self, features: torch.Tensor) -> torch.Tensor:
        """state_net(s): [B, feature_dim] -> [B, skill_dim]."""
        self._check("features", features, self.feature_dim)
        return self.state_net(features)

    def embed_transition(self, features: torch.Tensor,
                         next_features: torch.Tensor) -> torch.Tensor:
        """The key g(s, s') = pred_net([state_net(s), state_net(s')]): [B, skill_dim]."""
        if features.shape != next_features.shape:
            raise ValueError(f"features and next_features must have one shape, got "
                             f"{list(features.shape)} and {list(next_features.shape)}")
        self._check("features", features, self.feature_dim)
        both = self.state_net(torch.cat([features, next_features]))  # one pass for s and s'
        state, next_state = both.chunk(2)
        return self.pred_net(torch.cat([state, next_state], dim=1))

    def project_skill(self, skills: torch.Tensor) -> torch.Tensor:
        """The query h(z): [B, skill_dim] -> [B, skill_dim]."""
        self._check("skills", skills, self.skill_dim)
        return self.skill_net(skills)

    def forward(self, features: torch.Tensor, next_features: torch.Tensor,
                skills: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(query h(z), key g(s, s')), each [B, skill_dim]."""
        if skills.shape[0] != features.shape[0]:
            raise ValueError(f"{skills.shape[0]} skills for {features.shape[0]} transitions")
        return self.project_skill(skills), self.embed_transition(features, next_features)


def contrastive_loss(query: torch.Tensor, key: torch.Tensor,
                     temperature: float) -> tuple[torch.Tensor, torch.Tensor]:
    """CIC's NCE loss and its accuracy. query h(z) and key g(s, s'): [B, d], row i of each
    from one transition.

    logits_ij = cos(query_i, key_j) / temperature; loss = mean_i -log softmax_j(logits_i)_i,
    the cross-entropy of picking transition i's own key among the batch's B keys. Accuracy is
    the share of rows whose own key has the largest logit (chance: 1/B).

    This is the textbook InfoNCE. CIC's reference code (``compute_cpc_loss``) instead takes
    exp(logits_ii) / (sum_j exp(logits_ij) - e^(1/temperature)), subtracting the largest
    value an exp(logit) can take in place of the positive; the two have the same positive
    term and differ in the denominator only.
    """
    if query.dim() != 2 or query.shape != key.shape:
        raise ValueError(f"query and key must both be [B, d], got {list(query.shape)} and "
                         f"{list(key.shape)}")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    logits = F.normalize(query, dim=1) @ F.normalize(key, dim=1).T / temperature  # [B, B]
    positives = torch.arange(len(query), device=query.device)
    loss = F.cross_entropy(logits, positives)
    accuracy = (logits.detach().argmax(dim=1) == positives).float().mean()
    return loss, accuracy


def knn_intrinsic_reward(source: torch.Tensor, target: torch.Tensor, k: int,
                         average: bool = True) -> torch.Tensor:
    """APT's particle-based entropy reward, CIC's intrinsic reward. source [B1, d] (the rows
    rewarded), target [B2, d] (the particles, the batch) -> reward [B1].

    With d_i(1) <= ... <= d_i(k) the k smallest Euclidean distances from source_i to the rows
    of target: reward_i = log(1 + (1/k) sum_j d_i(j)) when ``average``, else
    log(1 + d_i(k)).

    Nothing is excluded: when source is target (as CIC calls it, on the batch's next states)
    each row's own zero distance is its nearest "neighbour". We keep it, as the reference
    does, because k = 12 was tuned with it: with ``average`` the sum then runs over the k - 1
    true neighbours, divided by k, and with the k-th distance that distance is the (k-1)-th
    true neighbour's. The reference's running-std normalisation and clipping (its ``APTArgs``)
    are not applied: the paper's table names neither.
    """
    if source.dim() != 2 or target.dim() != 2 or source.shape[1] != target.shape[1]:
        raise ValueError(f"source and target must be [B1, d] and [B2, d], got "
                         f"{list(source.shape)} and {list(target.shape)}")
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    if len(target) < k:
        raise ValueError(f"the k-nearest-neighbour reward with k = {k} needs a batch of at "
                         f"least {k} rows, got {len(target)}")
    # the exact difference-based distance: the matrix-product shortcut cdist takes for large
    # batches loses the zero self-distance to rounding
    distances = torch.cdist(source, target, compute_mode="donot_use_mm_for_euclid_dist")
    nearest = distances.topk(k, dim=1, largest=False, sorted=True).values  # [B1, k]
    spread = nearest.mean(dim=1) if average else nearest[:, -1]
    return torch.log1p(spread)


class CICObjective:
    """The discriminator and its AdamW optimiser: one contrastive update per call of
    :meth:`update`, and the intrinsic reward of transitions. Shapes: features, next_features
    [B, feature_dim] (see :class:`CICDiscriminator` for what they must be), skills
    [B, skill_dim]."""

    def __init__(self, feature_dim: int, config: CICConfig | None = None,
                 device: str | torch.device = "cpu"):
        self.config = config if config is not None else CICConfig()
        self.config.validate()
        self.device = torch.device(device)
        self.discriminator = CICDiscriminator(feature_dim, self.config.skill_dim,
                                              self.config.hidden,
                                              self.config.skill_projection).to(self.device)
        self.optimizer = torch.optim.AdamW(self.discriminator.parameters(),
                                           lr=self.config.learning_rate,
                                           weight_decay=self.config.weight_decay)
        self.step = 0

    def update(self, features: torch.Tensor, next_features: torch.Tensor,
               skills: torch.Tensor) -> dict[str, float]:
        """One gradient step on the contrastive loss of the batch; returns cic_loss and
        cic_accuracy (before the step) as floats."""
        query, key = self.discriminator(features.to(self.device),
                                        next_features.to(self.device), skills.to(self.device))
        loss, accuracy = contrastive_loss(query, key, self.config.temperature)
        if not torch.isfinite(loss):  # refuse the step before it touches the weights
            raise FloatingPointError(f"the CIC contrastive loss is {loss.item()} at step "
                                     f"{self.step}; the update was not applied")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.step += 1
        return {"cic_loss": loss.item(), "cic_accuracy": accuracy.item()}

    @torch.no_grad()
    def intrinsic_reward(self, features: torch.Tensor,
                         next_features: torch.Tensor) -> torch.Tensor:
        """The particle-entropy reward of each transition against the batch: [B], on
        ``self.device``, without gradient. The embedding is ``config.reward_embedding``'s:
        state_net(s') (the reference's) or g(s, s')."""
        features, next_features = features.to(self.device), next_features.to(self.device)
        if self.config.reward_embedding == "next_state":
            if next_features.shape != features.shape:
                raise ValueError(f"features and next_features must have one shape, got "
                                 f"{list(features.shape)} and {list(next_features.shape)}")
            embedding = self.discriminator.embed_state(next_features)
        else:
            embedding = self.discriminator.embed_transition(features, next_features)
        return knn_intrinsic_reward(embedding, embedding, self.config.knn_k,
                                    self.config.knn_average)

    def train_and_reward(self, features: torch.Tensor, next_features: torch.Tensor,
                         skills: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """One CIC step on a batch, in the reference's order (``agent/cic.py``, ``update``):
        the contrastive update first, then the intrinsic reward of every row measured with
        the updated discriminator. Returns (reward [B], without gradient, metrics with
        cic_reward_mean)."""
        metrics = self.update(features, next_features, skills)
        reward = self.intrinsic_reward(features, next_features)
        return reward, {**metrics, "cic_reward_mean": reward.mean().item()}

    # --- state ------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Discriminator, optimiser, step and the settings they were built with."""
        return {"discriminator": self.discriminator.state_dict(),
                "optimizer": self.optimizer.state_dict(), "step": self.step,
                "feature_dim": self.discriminator.feature_dim, "config": asdict(self.config)}

    def load_state_dict(self, state: dict) -> None:
        if state["feature_dim"] != self.discriminator.feature_dim:
            raise ValueError(f"the saved CIC discriminator reads {state['feature_dim']} "
                             f"features, this one {self.discriminator.feature_dim}")
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:  # this run's settings, not the saved ones
            group["lr"], group["weight_decay"] = (self.config.learning_rate,
                                                  self.config.weight_decay)
        self.step = int(state["step"])

