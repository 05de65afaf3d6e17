"""NAF policy: one network gives V(s), mu(s) and L(s); Q(s, a) = V(s) - 1/2 (a - mu)^T L L^T (a - mu).

Normalized Advantage Functions (Gu et al. 2016, "Continuous Deep Q-Learning with Model-based Acceleration",
https://arxiv.org/abs/1603.00748). The advantage is a concave quadratic in the action, so the greedy action
is ``mu(s)`` in closed form and Q-learning (here its double-Q form, see :class:`robust_rl.algos.naf.NAF`)
works on continuous actions.

Like SB3's TD3/SAC policies this one works in the *scaled* action space ``[-1, 1]^d``
(``squash_output=True``): ``mu = tanh(.)``, the replay buffer stores scaled actions and
:meth:`BasePolicy.predict` unscales them to the env's ``[low, high]``. ``V``, ``mu``, ``P`` and ``Q`` are all
in scaled action units.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from robust_rl.errors import UserError

DIAG_ACTIVATIONS = ("exp", "softplus")


#: The module a saved NAF zip names for its policy class: today's, and the one before the learner moved to
#: ``robust_rl.algos`` (every shipped DDQN zip). Loaders recognise both.
NAF_POLICY_MODULES: tuple[str, ...] = ("robust_rl.algos.naf_policy", "robust_rl.agents.naf_policy")


class NAFNetwork(BaseModel):
    """Features extractor -> MLP trunk -> heads ``V`` (scalar), ``mu`` (tanh, in [-1, 1]^d), ``L`` (d x d).

    ``L`` is lower triangular; its diagonal is ``exp`` (or ``softplus``) of the raw head output, kept in
    ``[exp(-log_diag_clip), exp(log_diag_clip)]`` so that ``P = L L^T`` stays symmetric positive definite
    and finite.

    :param observation_space: Observation space
    :param action_space: Action space (a ``Box``)
    :param net_arch: Hidden layer sizes of the shared trunk
    :param features_extractor: Network to extract features (a ``nn.Flatten()`` layer by default)
    :param features_dim: Number of features
    :param activation_fn: Activation function of the trunk
    :param normalize_images: Whether to divide image observations by 255
    :param diag_activation: ``"exp"`` or ``"softplus"``: makes the diagonal of ``L`` positive
    :param log_diag_clip: Bound on ``|log L_ii|``
    """

    features_extractor: BaseFeaturesExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        diag_activation: str = "exp",
        log_diag_clip: float = 5.0,
    ):
        super().__init__(observation_space, action_space, features_extractor=features_extractor,
                         normalize_images=normalize_images)
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.diag_activation = diag_activation
        self.log_diag_clip = log_diag_clip
        self.action_dim = d = get_action_dim(self.action_space)

        self.trunk = nn.Sequential(*create_mlp(features_dim, -1, net_arch, activation_fn))
        latent_dim = net_arch[-1] if len(net_arch) > 0 else features_dim
        self.value_head = nn.Linear(latent_dim, 1)
        self.mu_head = nn.Linear(latent_dim, d)
        self.l_head = nn.Linear(latent_dim, d * (d + 1) // 2)
        rows, cols = th.tril_indices(d, d)
        self.register_buffer("_tril_rows", rows, persistent=False)
        self.register_buffer("_tril_cols", cols, persistent=False)
        self.register_buffer("_diag_mask", (rows == cols), persistent=False)

    def forward(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``(V (n,), mu (n, d), L (n, d, d))`` for a batch of (preprocessed) observations."""
        latent = self.trunk(self.extract_features(obs, self.features_extractor))
        value = self.value_head(latent).squeeze(-1)
        mu = th.tanh(self.mu_head(latent))
        raw = self.l_head(latent)
        if self.diag_activation == "exp":
            diag = th.exp(raw.clamp(-self.log_diag_clip, self.log_diag_clip))
        else:
            diag = F.softplus(raw).clamp(math.exp(-self.log_diag_clip), math.exp(self.log_diag_clip))
        entries = th.where(self._diag_mask, diag, raw)
        lower = raw.new_zeros(raw.shape[0], self.action_dim, self.action_dim)
        lower[:, self._tril_rows, self._tril_cols] = entries
        return value, mu, lower

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dict(net_arch=self.net_arch, features_dim=self.features_dim, activation_fn=self.activation_fn,
                         features_extractor=self.features_extractor, diag_activation=self.diag_activation,
                         log_diag_clip=self.log_diag_clip))
        return data


class NAFPolicy(BasePolicy):
    """Policy class for NAF: an online :class:`NAFNetwork` and its target copy (like TD3's actor/actor_target).

    Public API used by the attack code (``obs`` is an already preprocessed/normalized observation batch tensor,
    actions are in scaled units ``[-1, 1]^d``):

    * :meth:`naf_terms` ``(obs, target=False) -> (V (n,), mu (n, d), P (n, d, d))``
    * :meth:`q_value` ``(obs, actions, target=False) -> Q (n,)``, differentiable w.r.t. ``actions``
    * :meth:`_predict` ``(obs, deterministic) -> mu`` (greedy action)

    :param observation_space: Observation space
    :param action_space: Action space (a ``Box``)
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: Hidden layer sizes of the shared trunk (default ``[256, 256]``)
    :param activation_fn: Activation function
    :param features_extractor_class: Features extractor to use
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor
    :param normalize_images: Whether to divide image observations by 255
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, for the optimizer
    :param diag_activation: ``"exp"`` (default) or ``"softplus"``, for the diagonal of ``L``
    :param log_diag_clip: Bound on ``|log L_ii|`` (default 5: ``P_ii`` in about ``[4.5e-5, 2.2e4]``)
    """

    naf_net: NAFNetwork
    naf_net_target: NAFNetwork

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        diag_activation: str = "exp",
        log_diag_clip: float = 5.0,
    ):
        if not isinstance(action_space, spaces.Box):
            raise UserError(f"NAFPolicy needs a Box action space, got {action_space!r}; "
                             "use DQN for discrete actions")
        if net_arch is None:
            net_arch = [256, 256]
        if not isinstance(net_arch, (list, tuple)) or not all(isinstance(n, int) and n > 0 for n in net_arch):
            raise UserError(f"net_arch must be a list of positive layer sizes, e.g. [256, 256]; got {net_arch!r}")
        if diag_activation not in DIAG_ACTIVATIONS:
            raise UserError(f"diag_activation must be one of {DIAG_ACTIVATIONS}, got {diag_activation!r}")
        if not log_diag_clip > 0:
            raise UserError(f"log_diag_clip must be > 0 (e.g. 5.0), got {log_diag_clip!r}")
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=normalize_images,
        )
        self.net_arch = list(net_arch)
        self.activation_fn = activation_fn
        self.net_args = {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "net_arch": self.net_arch,
            "activation_fn": self.activation_fn,
            "normalize_images": normalize_images,
            "diag_activation": diag_activation,
            "log_diag_clip": float(log_diag_clip),
        }
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        """Create the online and target networks and the optimizer; the target starts as a copy, in eval mode."""
        self.naf_net = self.make_naf_net()
        self.naf_net_target = self.make_naf_net()
        self.naf_net_target.load_state_dict(self.naf_net.state_dict())
        self.naf_net_target.set_training_mode(False)
        for param in self.naf_net_target.parameters():
            param.requires_grad_(False)
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.naf_net.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def make_naf_net(self) -> NAFNetwork:
        """A fresh network with its own features extractor (online and target never share one)."""
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return NAFNetwork(**net_args).to(self.device)

    def _net(self, target: bool) -> NAFNetwork:
        return self.naf_net_target if target else self.naf_net

    def naf_terms(self, obs: th.Tensor, target: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``(V (n,), mu (n, d), P (n, d, d))`` of the online (or target) network; ``P = L L^T`` is SPD.

        :param obs: Preprocessed/normalized observation batch
        :param target: Use the target network instead of the online one
        """
        value, mu, lower = self._net(target)(obs)
        return value, mu, lower @ lower.transpose(-1, -2)

    def q_value(self, obs: th.Tensor, actions: th.Tensor, target: bool = False) -> th.Tensor:
        """``Q(s, a) = V(s) - 1/2 (a - mu)^T P (a - mu)``, shape ``(n,)``, differentiable w.r.t. ``actions``.

        :param obs: Preprocessed/normalized observation batch
        :param actions: Scaled actions ``(n, d)`` (in ``[-1, 1]`` for in-box actions)
        :param target: Use the target network instead of the online one
        """
        value, mu, lower = self._net(target)(obs)
        return self._quadratic_q(value, mu, lower, actions)

    @staticmethod
    def _quadratic_q(value: th.Tensor, mu: th.Tensor, lower: th.Tensor, actions: th.Tensor) -> th.Tensor:
        # (a - mu)^T L L^T (a - mu) = ||L^T (a - mu)||^2
        diff = (actions.reshape(mu.shape) - mu).unsqueeze(-1)
        return value - 0.5 * (lower.transpose(-1, -2) @ diff).squeeze(-1).pow(2).sum(-1)

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        """The greedy action ``mu(s)`` (scaled); ``deterministic`` is ignored, exploration is action noise."""
        return self.naf_net(observation)[1]

    def set_training_mode(self, mode: bool) -> None:
        """Put the online network in training (or eval) mode; the target always stays in eval mode."""
        self.naf_net.set_training_mode(mode)
        self.training = mode

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                lr_schedule=self._dummy_schedule,  # not needed for loading the policy alone
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
                diag_activation=self.net_args["diag_activation"],
                log_diag_clip=self.net_args["log_diag_clip"],
            )
        )
        return data


MlpPolicy = NAFPolicy
