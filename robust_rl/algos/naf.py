"""NAF ("DDQN for continuous actions") as a stable-baselines3 off-policy algorithm.

Normalized Advantage Functions, Gu et al. 2016, "Continuous Deep Q-Learning with Model-based Acceleration"
(https://arxiv.org/abs/1603.00748): ``Q(s, a) = V(s) - 1/2 (a - mu(s))^T P(s) (a - mu(s))`` with
``P = L L^T`` (see :mod:`robust_rl.algos.naf_policy`), trained by double Q-learning::

    y = r + gamma * (1 - done) * Q_target(s', mu_online(s'))

The online network picks the next action, the target network evaluates it (``Q_target(s', mu_target(s'))``
would just be ``V_target(s')``). Usage is that of any SB3 model::

    model = NAF("MlpPolicy", "Pendulum-v1", learning_starts=1000, verbose=1).learn(20_000)
    model.save("naf_pendulum"); model = NAF.load("naf_pendulum")
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import (
    ActionNoise,
    NormalActionNoise,
    OrnsteinUhlenbeckActionNoise,
    VectorizedActionNoise,
)
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import LinearSchedule, get_parameters_by_name, polyak_update
from torch.nn import functional as F

from robust_rl.algos.naf_policy import NAFNetwork, NAFPolicy
from robust_rl.algos.naf_worst import worst_case_q
from robust_rl.errors import UserError

__all__ = ["NAF", "NAFPolicy"]

SelfNAF = TypeVar("SelfNAF", bound="NAF")

LOSSES = ("huber", "mse")
EXPLORATION_NOISES = ("gaussian", "ou")


class NAF(OffPolicyAlgorithm):
    """
    Normalized Advantage Functions with double Q-learning (continuous-action DDQN).

    :param policy: The policy model to use (``"MlpPolicy"`` or :class:`NAFPolicy`)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Learning rate for Adam, a constant or a function of the progress remaining (1 -> 0)
    :param buffer_size: Size of the replay buffer
    :param learning_starts: How many steps of uniformly random actions to collect before learning starts
    :param batch_size: Minibatch size for each gradient update
    :param tau: The soft update coefficient ("Polyak update", between 0 and 1); 1 for hard updates
    :param gamma: The discount factor
    :param train_freq: Update the model every ``train_freq`` steps, or a tuple like ``(5, "step")`` or
        ``(2, "episode")``
    :param gradient_steps: Gradient steps after each rollout (``-1``: as many as environment steps collected)
    :param action_noise: Exploration noise added to the (scaled) greedy action. When ``None``, NAF builds its
        own from ``exploration_noise`` / ``exploration_std`` (set ``exploration_std=0`` for none)
    :param replay_buffer_class: Replay buffer class to use; ``None`` selects it automatically
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation
    :param optimize_memory_usage: Enable the memory-efficient variant of the replay buffer
    :param n_steps: n-step returns (with SB3's ``NStepReplayBuffer``) when ``replay_buffer_class`` is ``None``
    :param target_update_interval: Update the target network every this many *gradient steps*
        (polyak with ``tau``; ``tau=1.0, target_update_interval=N`` gives DQN-style hard copies)
    :param exploration_noise: Internal noise type: ``"gaussian"`` (std ``exploration_std``) or ``"ou"``
        (SB3's ``OrnsteinUhlenbeckActionNoise`` with sigma ``exploration_std``)
    :param exploration_std: Noise scale in scaled action units (the box is ``[-1, 1]``)
    :param exploration_final_std: If set, the internal noise scale decays linearly from ``exploration_std``
        to this value over the first ``exploration_fraction`` of training
    :param exploration_fraction: Fraction of the training over which the noise scale decays
    :param loss: TD loss, ``"huber"`` (``huber_delta``) or ``"mse"``
    :param huber_delta: Threshold of the Huber loss, in (scaled) return units
    :param max_grad_norm: Clip the gradient norm to this value (``None``: no clipping)
    :param reward_scale: Rewards are multiplied by this in the TD target (Q values are in scaled units)
    :param robust_eps: Radius (l2, scaled action units) of the action perturbation the worst-case target
        assumes at the next state (see :mod:`robust_rl.algos.naf_worst`); 0 for the plain double-Q target
    :param robust_weight: Mixing weight ``w`` of the worst case in the target:
        ``(1 - w) Q_target(s', mu(s')) + w min_{||d|| <= robust_eps} Q_target(s', mu(s') + d)``
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: The log location for tensorboard (if None, no logging)
    :param policy_kwargs: Additional arguments for the policy (``net_arch``, ``activation_fn``, ...)
    :param verbose: Verbosity level: 0 none, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": NAFPolicy}
    policy: NAFPolicy
    naf_net: NAFNetwork
    naf_net_target: NAFNetwork

    @classmethod
    def load(cls, path, env=None, device="auto", custom_objects=None, **kwargs):
        """SB3's ``load``, with the policy class given rather than unpickled from the zip: a zip saved before
        the learner moved to ``robust_rl.algos`` names ``robust_rl.agents.naf_policy``, which no longer exists."""
        custom_objects = {"policy_class": NAFPolicy, **(custom_objects or {})}
        return super().load(path, env=env, device=device, custom_objects=custom_objects, **kwargs)

    def __init__(
        self,
        policy: str | type[NAFPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 1,
        exploration_noise: str = "gaussian",
        exploration_std: float = 0.1,
        exploration_final_std: float | None = None,
        exploration_fraction: float = 1.0,
        loss: str = "huber",
        huber_delta: float = 1.0,
        max_grad_norm: float | None = 10.0,
        reward_scale: float = 1.0,
        robust_eps: float = 0.0,
        robust_weight: float = 0.0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        _check_args(tau=tau, gamma=gamma, target_update_interval=target_update_interval,
                    exploration_noise=exploration_noise, exploration_std=exploration_std,
                    exploration_final_std=exploration_final_std, exploration_fraction=exploration_fraction,
                    loss=loss, huber_delta=huber_delta, max_grad_norm=max_grad_norm, reward_scale=reward_scale)
        _check_robust(robust_eps, robust_weight)
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
            support_multi_env=True,
        )
        self.target_update_interval = int(target_update_interval)
        self.exploration_noise = exploration_noise
        self.exploration_std = float(exploration_std)
        self.exploration_final_std = None if exploration_final_std is None else float(exploration_final_std)
        self.exploration_fraction = float(exploration_fraction)
        self.loss = loss
        self.huber_delta = float(huber_delta)
        self.max_grad_norm = None if max_grad_norm is None else float(max_grad_norm)
        self.reward_scale = float(reward_scale)
        self.robust_eps = float(robust_eps)
        self.robust_weight = float(robust_weight)
        # NAF owns (and may decay) the exploration noise only when the user passed none
        self._internal_noise = action_noise is None
        self.current_exploration_std = self.exploration_std

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._create_aliases()
        # Copy running stats, see SB3 GH issue #996
        self.batch_norm_stats = get_parameters_by_name(self.naf_net, ["running_"])
        self.batch_norm_stats_target = get_parameters_by_name(self.naf_net_target, ["running_"])
        final = self.exploration_std if self.exploration_final_std is None else self.exploration_final_std
        self.exploration_schedule = LinearSchedule(self.exploration_std, final, self.exploration_fraction)
        # After NAF.load, the saved noise object (with its state) is already in place
        if self._internal_noise and self.action_noise is None and self.exploration_std > 0:
            self.action_noise = self._make_noise(self.exploration_std)

    def _create_aliases(self) -> None:
        self.naf_net = self.policy.naf_net
        self.naf_net_target = self.policy.naf_net_target

    def _make_noise(self, std: float) -> ActionNoise:
        dim = int(np.prod(self.action_space.shape))  # type: ignore[union-attr]
        mean, sigma = np.zeros(dim, dtype=np.float32), np.full(dim, std, dtype=np.float32)
        if self.exploration_noise == "ou":
            return OrnsteinUhlenbeckActionNoise(mean=mean, sigma=sigma)
        return NormalActionNoise(mean=mean, sigma=sigma)

    def _on_step(self) -> None:
        """Decay the internal exploration noise (called by ``collect_rollouts`` after every env step)."""
        if not (self._internal_noise and self.action_noise is not None and self.exploration_final_std is not None):
            return
        self.current_exploration_std = float(self.exploration_schedule(self._current_progress_remaining))
        noises = (self.action_noise.noises if isinstance(self.action_noise, VectorizedActionNoise)
                  else [self.action_noise])
        for noise in noises:
            noise._sigma = np.full_like(noise._sigma, self.current_exploration_std)  # type: ignore[attr-defined]
        self.logger.record("rollout/exploration_std", self.current_exploration_std)

    def _td_target(self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor,
                   discounts: th.Tensor | float | None = None) -> th.Tensor:
        """Double-Q target ``reward_scale * r + discount * (1 - done) * Q_target(s', mu_online(s'))``, shape (n,).

        With ``robust_weight > 0`` the next-state term mixes in the exact worst case of ``Q_target`` over the
        ``robust_eps`` ball around ``mu_online(s')``.

        :param next_obs: Preprocessed next observations (n, ...)
        :param rewards: Rewards (n,) or (n, 1)
        :param dones: Termination flags (n,) or (n, 1); time-outs are already zero in SB3's replay buffer
        :param discounts: Per-sample discounts (n-step buffer) or a float; ``None`` means ``gamma``
        """
        with th.no_grad():
            next_mu = self.policy.naf_net(next_obs)[1]
            if self.robust_weight > 0 and self.robust_eps > 0:
                value, mu_t, P = self.policy.naf_terms(next_obs, target=True)
                diff = (next_mu - mu_t).unsqueeze(-1)
                nominal = value - 0.5 * (diff.transpose(-1, -2) @ P @ diff).reshape(-1)
                worst = worst_case_q(value, mu_t, P, next_mu, self.robust_eps)
                next_q = (1.0 - self.robust_weight) * nominal + self.robust_weight * worst
            else:
                next_q = self.policy.q_value(next_obs, next_mu, target=True)
            discount = self.gamma if discounts is None else discounts
            if isinstance(discount, th.Tensor):
                discount = discount.reshape(-1)
            return self.reward_scale * rewards.reshape(-1) + (1.0 - dones.reshape(-1)) * discount * next_q

    def _update_target(self) -> None:
        polyak_update(self.naf_net.parameters(), self.naf_net_target.parameters(), self.tau)
        polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses, q_means, target_means, grad_norms = [], [], [], []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            target_q = self._td_target(replay_data.next_observations, replay_data.rewards, replay_data.dones,
                                       replay_data.discounts)
            current_q = self.policy.q_value(replay_data.observations, replay_data.actions)
            if self.loss == "huber":
                loss = F.huber_loss(current_q, target_q, delta=self.huber_delta)
            else:
                loss = F.mse_loss(current_q, target_q)

            self.policy.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                grad_norms.append(float(th.nn.utils.clip_grad_norm_(self.naf_net.parameters(), self.max_grad_norm)))
            self.policy.optimizer.step()

            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self._update_target()
            losses.append(loss.item())
            q_means.append(current_q.mean().item())
            target_means.append(target_q.mean().item())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        self.logger.record("train/q_mean", np.mean(q_means))
        self.logger.record("train/target_q_mean", np.mean(target_means))
        if grad_norms:
            self.logger.record("train/grad_norm", np.mean(grad_norms))

    def learn(
        self: SelfNAF,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "NAF",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfNAF:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "naf_net", "naf_net_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []


def _check_args(*, tau: float, gamma: float, target_update_interval: int, exploration_noise: str,
                exploration_std: float, exploration_final_std: float | None, exploration_fraction: float,
                loss: str, huber_delta: float, max_grad_norm: float | None, reward_scale: float) -> None:
    """Raise ``ValueError`` naming the bad argument, its value and the fix."""
    if not 0.0 < tau <= 1.0:
        raise UserError(f"tau must be in (0, 1] (0.005 for soft updates, 1.0 for hard copies), got {tau!r}")
    if not 0.0 <= gamma <= 1.0:
        raise UserError(f"gamma must be in [0, 1], got {gamma!r}")
    if isinstance(target_update_interval, bool) or not isinstance(target_update_interval, (int, np.integer)) \
            or target_update_interval < 1:
        raise UserError(f"target_update_interval must be a positive integer (gradient steps), "
                         f"got {target_update_interval!r}")
    if exploration_noise not in EXPLORATION_NOISES:
        raise UserError(f"exploration_noise must be one of {EXPLORATION_NOISES}, got {exploration_noise!r}; "
                         "pass action_noise=... for any other ActionNoise")
    if not exploration_std >= 0:
        raise UserError(f"exploration_std must be >= 0 (scaled action units, e.g. 0.1), got {exploration_std!r}")
    if exploration_final_std is not None and not exploration_final_std >= 0:
        raise UserError(f"exploration_final_std must be >= 0 or None (no decay), got {exploration_final_std!r}")
    if not 0.0 < exploration_fraction <= 1.0:
        raise UserError(f"exploration_fraction must be in (0, 1], got {exploration_fraction!r}")
    if loss not in LOSSES:
        raise UserError(f"loss must be one of {LOSSES}, got {loss!r}")
    if not huber_delta > 0:
        raise UserError(f"huber_delta must be > 0 (e.g. 1.0), got {huber_delta!r}")
    if max_grad_norm is not None and not max_grad_norm > 0:
        raise UserError(f"max_grad_norm must be > 0, or None to disable clipping, got {max_grad_norm!r}")
    if not reward_scale > 0:
        raise UserError(f"reward_scale must be > 0 (e.g. 1.0), got {reward_scale!r}")


def _check_robust(robust_eps: float, robust_weight: float) -> None:
    if not (isinstance(robust_eps, (int, float)) and np.isfinite(robust_eps) and robust_eps >= 0):
        raise UserError(f"robust_eps must be a finite number >= 0 (l2 radius in scaled action units, e.g. 0.2), "
                         f"got {robust_eps!r}")
    if not (isinstance(robust_weight, (int, float)) and 0.0 <= robust_weight <= 1.0):
        raise UserError(f"robust_weight must be in [0, 1] (0: plain double-Q target), got {robust_weight!r}")
