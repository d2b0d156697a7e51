"""The mutual reward of Wu et al. (RA-L 2024), Sec. III-B, as pure `jax.numpy` functions.

Each distance phi (object position, object orientation, finger joints) is normalised to
psi = eps / (phi + eps) in [0, 1]; the mutual reward scales the weighted sum of the three by the
*smallest* of them, so that improving two criteria while the third stays poor earns little. That is
what keeps PPO from the local minimum the sum reward falls into (Table I: PPO-Sum 0.0% vs 58.0%).
All functions broadcast over leading batch dimensions.
"""

from __future__ import annotations

import jax.numpy as jnp

# Sec. III-B and IV-C: eps_p = 1 cm, eps_theta = 0.1 rad, eps_j = 0.2 rad (equal to the success
# thresholds); w_p = w_theta = w_j = 3, w_ap = -0.01, w_succ = 800.
EPS = (0.01, 0.1, 0.2)
WEIGHTS = (3.0, 3.0, 3.0)
ACTION_PENALTY_WEIGHT = -0.01
SUCCESS_WEIGHT = 800.0
KINDS = ("mutual", "sum", "authors")  # total_reward's kinds; env.Settings holds an index into these


def normalize(dist, eps):
    """psi(phi, eps) = eps / (phi + eps): 1 at zero distance, 1/2 at phi = eps, -> 0 far away."""
    return eps / (dist + eps)


def _normalized(pos_dist, ori_dist, joint_dist, eps):
    return normalize(pos_dist, eps[0]), normalize(ori_dist, eps[1]), normalize(joint_dist, eps[2])


def sum_distance_reward(pos_dist, ori_dist, joint_dist, eps=EPS, weights=WEIGHTS):
    """PPO-Sum's distance reward: w_p psi_p + w_theta psi_theta + w_j psi_j."""
    psi_p, psi_o, psi_j = _normalized(pos_dist, ori_dist, joint_dist, eps)
    return weights[0] * psi_p + weights[1] * psi_o + weights[2] * psi_j


def mutual_distance_reward(pos_dist, ori_dist, joint_dist, eps=EPS, weights=WEIGHTS):
    """r_dist = min(psi_p, psi_theta, psi_j) * (w_p psi_p + w_theta psi_theta + w_j psi_j)."""
    psi_p, psi_o, psi_j = _normalized(pos_dist, ori_dist, joint_dist, eps)
    scale = jnp.minimum(jnp.minimum(psi_p, psi_o), psi_j)
    return scale * (weights[0] * psi_p + weights[1] * psi_o + weights[2] * psi_j)


def authors_distance_reward(pos_dist, ori_dist, joint_dist, eps=EPS):
    """The authors' early code: 0.3 * m * (1/(theta+0.1) + 0.1/(d+0.01) + 2/(e+0.2)), where
    m = min(psi_theta, psi_p, psi_j) (the authors' code's variant of the paper's reward)."""
    psi_p, psi_o, psi_j = _normalized(pos_dist, ori_dist, joint_dist, eps)
    scale = jnp.minimum(jnp.minimum(psi_p, psi_o), psi_j)
    return 0.3 * scale * (1.0 / (ori_dist + 0.1) + 0.1 / (pos_dist + 0.01) + 2.0 / (joint_dist + 0.2))


def total_reward(pos_dist, ori_dist, joint_dist, base_action, success, kind: str = "mutual",
                 eps=EPS, weights=WEIGHTS):
    """r = r_dist + w_ap * ||a_base||_2 + w_succ * 1[success] (Sec. III-B).

    Args:
      pos_dist, ori_dist, joint_dist: (...,) distances (m, rad, rad).
      base_action: (..., 6) the hand-base part of the action.
      success: (...,) bool.
      kind: "mutual" (ours), "sum" (PPO-Sum) or "authors" (the early code's variant, whose action
        penalty is on the squared norm).
    Returns:
      (...,) rewards.
    """
    if kind == "mutual":
        dist = mutual_distance_reward(pos_dist, ori_dist, joint_dist, eps, weights)
    elif kind == "sum":
        dist = sum_distance_reward(pos_dist, ori_dist, joint_dist, eps, weights)
    elif kind == "authors":
        dist = authors_distance_reward(pos_dist, ori_dist, joint_dist, eps)
    else:
        raise ValueError(f"unknown reward kind {kind!r}; use one of {', '.join(KINDS)}")
    action_norm = jnp.linalg.norm(base_action, axis=-1)
    if kind == "authors":
        action_norm = action_norm**2
    return dist + ACTION_PENALTY_WEIGHT * action_norm + SUCCESS_WEIGHT * success.astype(dist.dtype)
