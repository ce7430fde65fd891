"""The math of the paper as small pure functions: tensors in, tensors out.

Every function here is short enough to check by hand; the tests do exactly that.

Shapes: ``T`` is the number of time steps, ``N`` the number of parallel environments. Functions
that take (T,) also take (T, N): time is always the first dimension.

Episode ends. ``terminated[t]`` means s_{t+1} is terminal (its value is 0, e.g. the car left
the road). ``truncated[t]`` means the episode was cut by a time limit after step t: s_{t+1} is
not terminal, so we bootstrap from V(s_{t+1}) (CleanRL's and the paper's eq. 4 ``V(s_T)``
term). Either one stops the sums from running into the next episode.
"""
from __future__ import annotations

import torch

# --------------------------------------------------------------------------------------------
# Returns: the "goodness" Psi_t of eq. (3)
# --------------------------------------------------------------------------------------------


def discounted_returns(rew: torch.Tensor, gamma: float, done: torch.Tensor | None = None) -> torch.Tensor:
    """Reward-to-go G_t = r_t + gamma * G_{t+1}, restarted after every episode end.

    Args:
        rew: rewards r_t, shape (T,) or (T, N).
        gamma: discount factor in [0, 1].
        done: optional bool, True where the episode ended after step t (same shape).

    Returns:
        G, same shape as ``rew``: G_t = sum_{k=t}^{end} gamma^(k-t) r_k.

    >>> discounted_returns(torch.tensor([1., 1., 1.]), 0.5)
    tensor([1.7500, 1.5000, 1.0000])
    """
    not_done = torch.ones_like(rew) if done is None else 1.0 - done.to(rew.dtype)
    ret = torch.zeros_like(rew)
    running = torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        running = rew[t] + gamma * not_done[t] * running
        ret[t] = running
    return ret


def episode_totals(rew: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """Psi_t = total reward of the whole episode that step t belongs to (undiscounted).

    Args:
        rew, done: shape (T,) or (T, N); ``done[t]`` True where an episode ended after step t.
        The last step closes the last (possibly partial) episode.

    >>> episode_totals(torch.tensor([1., 2., 3., 4.]), torch.tensor([False, True, False, False]))
    tensor([3., 3., 7., 7.])
    """
    # Reward-to-go with gamma = 1 gives each episode's total at its first step; carry it forward.
    rtg = discounted_returns(rew, 1.0, done)
    total = torch.empty_like(rew)
    start = torch.ones_like(rew[0], dtype=torch.bool)  # step 0 starts an episode
    current = rtg[0]
    for t in range(rew.shape[0]):
        current = torch.where(start, rtg[t], current)
        total[t] = current
        start = done[t].to(torch.bool)
    return total


# --------------------------------------------------------------------------------------------
# Advantages: eq. (4) and its generalisation GAE(lambda)
# --------------------------------------------------------------------------------------------


def eq4_advantage(rew: torch.Tensor, val: torch.Tensor, last_val: torch.Tensor | float, gamma: float) -> torch.Tensor:
    """The advantage of eq. (4) for ONE trajectory of length T, computed literally as a sum.

        A_t = -V(s_t) + r_t + gamma r_{t+1} + ... + gamma^(T-1-t) r_{T-1} + gamma^(T-t) V(s_T)

    (The paper prints the exponent of the last reward as T-t+1, a typo carried over from the
    PPO paper; the exponent of r_k is k-t, so r_{T-1} gets gamma^(T-1-t). errata.md, erratum 5.)

    Args:
        rew: r_0 .. r_{T-1}, shape (T,).
        val: V(s_0) .. V(s_{T-1}), shape (T,).
        last_val: V(s_T), the bootstrap value of the state after the last step.

    Returns:
        A_0 .. A_{T-1}, shape (T,). O(T^2): for teaching; ``gae_advantages`` is the fast way.
    """
    T = rew.shape[0]
    adv = torch.empty_like(rew)
    for t in range(T):
        powers = gamma ** torch.arange(T - t, dtype=rew.dtype)  # gamma^0 .. gamma^(T-1-t)
        adv[t] = -val[t] + (powers * rew[t:]).sum() + gamma ** (T - t) * last_val
    return adv


def td_residuals(rew: torch.Tensor, val: torch.Tensor, next_val: torch.Tensor, terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """delta_t = r_t + gamma * V(s_{t+1}) * (1 - terminated_t) - V(s_t)."""
    return rew + gamma * next_val * (1.0 - terminated.to(rew.dtype)) - val


def gae_advantages(
    rew: torch.Tensor,
    val: torch.Tensor,
    next_val: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> torch.Tensor:
    """Generalised advantage estimation: A_t = sum_l (gamma lambda)^l delta_{t+l}, within an episode.

    With gae_lambda = 1 and one trajectory this is exactly eq. (4); with gae_lambda = 0 it is the
    one-step TD residual delta_t.

    Args:
        rew: r_t, shape (T,) or (T, N).
        val: V(s_t), same shape.
        next_val: V(s_{t+1}) of the state that followed step t: the next observation, or, where
            the episode was truncated after step t, the final observation before the reset.
            Its value where ``terminated`` is ignored.
        terminated, truncated: bool, same shape.
        gamma: discount factor; gae_lambda: the GAE lambda in [0, 1].

    Returns:
        advantages, same shape as ``rew``.
    """
    delta = td_residuals(rew, val, next_val, terminated, gamma)
    not_done = 1.0 - (terminated | truncated).to(rew.dtype)
    adv = torch.zeros_like(rew)
    running = torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        running = delta[t] + gamma * gae_lambda * not_done[t] * running
        adv[t] = running
    return adv


# --------------------------------------------------------------------------------------------
# Objectives: eq. (3) and eq. (5)
# --------------------------------------------------------------------------------------------


def policy_gradient_loss(logp: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
    """Loss whose gradient is minus eq. (3): -mean_t[ Psi_t * log pi_theta(a_t|s_t) ].

    ``psi`` is treated as a constant (detached): it weighs the ascent direction, it is not
    differentiated.
    """
    return -(psi.detach() * logp).mean()


def clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip_eps: float) -> torch.Tensor:
    """PPO's clipped objective of eq. (5), per sample (to be maximised):

        min( R_t * A_t,  clip(R_t, 1 - eps, 1 + eps) * A_t ),   R_t = pi_theta / pi_theta_old

    The paper prints clip(R_t * A_t, 1 +- eps); PPO clips the ratio R_t (errata.md, erratum 4).
    For A > 0 the objective stops growing once R > 1 + eps; for A < 0 once R < 1 - eps.
    """
    clipped = torch.clamp(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return torch.minimum(ratio * adv, clipped * adv)


def normalize(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(x - mean) / (std + eps): advantage normalisation.

    A single value has no spread to divide by: it is returned unchanged (as Stable-Baselines3
    does for a minibatch of one), not turned into 0.
    """
    return (x - x.mean()) / (x.std() + eps) if x.numel() > 1 else x


# --------------------------------------------------------------------------------------------
# Gradient clipping, and the scale of the rewards
# --------------------------------------------------------------------------------------------


@torch.no_grad()
def grad_norm(params) -> torch.Tensor:
    """||g||: the norm of the gradients of ``params`` taken as one vector (parameters without a
    gradient count as 0). A 0-d tensor."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return torch.zeros(())
    return torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)


def clip_factor(norm: torch.Tensor, max_norm: float) -> torch.Tensor:
    """min(1, max_norm / (||g|| + 1e-6)): what gradient-norm clipping multiplies the gradients by.

    >>> clip_factor(torch.tensor(2.0), 0.5)
    tensor(0.2500)
    >>> clip_factor(torch.tensor(0.1), 0.5)
    tensor(1.)
    """
    return torch.clamp(max_norm / (norm + 1e-6), max=1.0)


def discounted_running_returns(rew: torch.Tensor, done: torch.Tensor, gamma: float,
                               start: torch.Tensor) -> torch.Tensor:
    """The running discounted return of each env, forwards in time: R_t = gamma R_{t-1} + r_t.

    What reward normalisation measures (Stable-Baselines3's ``VecNormalize(norm_reward=True)``,
    gymnasium's ``NormalizeReward``): ``start`` is R_{-1} (N,), the return carried over from the
    last epoch; after a step that ends an episode (``done[t]``) the next step starts from 0.

    >>> discounted_running_returns(torch.tensor([[1.], [1.], [1.]]), torch.tensor([[False], [True], [False]]),
    ...                            0.5, torch.zeros(1)).flatten()
    tensor([1.0000, 1.5000, 1.0000])
    """
    out = torch.empty_like(rew)
    running = start.to(rew.dtype)
    for t in range(rew.shape[0]):
        running = gamma * running + rew[t]
        out[t] = running
        running = running * (1.0 - done[t].to(rew.dtype))
    return out


class ReturnScale:
    """Rewards divided by the running standard deviation of the discounted return (reward normalisation).

    r_t <- r_t / sqrt(Var[R] + eps), R the running discounted return of ``discounted_running_returns``,
    its variance taken over every step seen so far (Chan et al.'s parallel update, as the observation
    normaliser does it); updated with an epoch's returns before that epoch is scaled. The rewards are
    not centred (that would change which episodes are long), and not clipped. Its state travels in a
    PPO snapshot, so that a resumed run scales as an uninterrupted one.
    """

    def __init__(self, num_envs: int, gamma: float, eps: float = 1e-8):
        self.gamma, self.eps = gamma, eps
        self.returns = torch.zeros(num_envs, dtype=torch.float64)  # R of each env's running episode
        self.count, self.mean, self.var = 1e-4, 0.0, 1.0

    def __call__(self, rew: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Fold an epoch's (T, N) returns into the statistics; return its rewards scaled."""
        returns = discounted_running_returns(rew.double(), done, self.gamma, self.returns)
        self.returns = returns[-1] * (1.0 - done[-1].double())
        b_mean, b_var, b_count = float(returns.mean()), float(returns.var(unbiased=False)), returns.numel()
        delta, total = b_mean - self.mean, self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.mean, self.var, self.count = self.mean + delta * b_count / total, m2 / total, total
        return (rew / (self.var + self.eps) ** 0.5).to(rew.dtype)

    @property
    def scale(self) -> float:
        """What the rewards are divided by now."""
        return (self.var + self.eps) ** 0.5

    def state_dict(self) -> dict:
        return {"returns": self.returns.clone(), "count": self.count, "mean": self.mean, "var": self.var}

    def load_state_dict(self, state: dict) -> None:
        self.returns = torch.as_tensor(state["returns"], dtype=torch.float64).clone()
        self.count, self.mean, self.var = float(state["count"]), float(state["mean"]), float(state["var"])
