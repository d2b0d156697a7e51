"""The distances to a goal, success, and the mutual reward of Wu et al. (RA-L 2024), Sec. III-A, III-B and V-B,
as pure `jax.numpy` functions.

Each distance phi (object position, object orientation, finger joints) is normalised to
psi = eps / (phi + eps) in [0, 1]; the mutual reward scales the weighted sum of the three by the
*smallest* of them, so that improving two criteria while the third stays poor earns little. That is
what keeps PPO from the local minimum the sum reward falls into (Table I: PPO-Sum 0.0% vs 58.0%).
All functions broadcast over leading batch dimensions. `reward_terms` gives each term apart (env.py logs them as
metrics["reward/<term>"]); `action_rate_penalty` is ours, not the paper's (off by default).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from assets.rotations import orientation_distance

# Sec. III-B and IV-C: eps_p = 1 cm, eps_theta = 0.1 rad, eps_j = 0.2 rad (equal to the success
# thresholds); w_p = w_theta = w_j = 3, w_ap = -0.01, w_succ = 800.
EPS = (0.01, 0.1, 0.2)
WEIGHTS = (3.0, 3.0, 3.0)
ACTION_PENALTY_WEIGHT = -0.01
SUCCESS_WEIGHT = 800.0
KINDS = ("mutual", "sum", "authors")  # total_reward's kinds; env.Settings holds an index into these


def distances(obj_pos_palm, obj_quat_palm, finger_joints, goal_pos, goal_quat, goal_joints):
    """(position m, orientation rad, finger-joint L2 rad) between the current and the goal grasp, the object's pose
    in the palm frame (Sec. III-A)."""
    return (jnp.linalg.norm(obj_pos_palm - goal_pos, axis=-1), orientation_distance(obj_quat_palm, goal_quat),
            jnp.linalg.norm(finger_joints - goal_joints, axis=-1))


def is_success(pos_dist, ori_dist, joint_dist, thresholds=(0.01, 0.1, 0.2)):
    """All three distances within the thresholds (Sec. V-B: 1 cm, 0.1 rad, 0.2 rad)."""
    return (pos_dist <= thresholds[0]) & (ori_dist <= thresholds[1]) & (joint_dist <= thresholds[2])


class RewardTerms(NamedTuple):
    """The paper's reward, term by term (Sec. III-B); each (...,)."""

    psi_pos: jax.Array  # psi_p, of the object's position distance
    psi_ori: jax.Array  # psi_theta, of its orientation distance
    psi_joint: jax.Array  # psi_j, of the finger joints' distance
    psi_min: jax.Array  # min(psi_p, psi_theta, psi_j): the mutual reward's scale
    distance: jax.Array  # r_dist of the reward kind
    action_penalty: jax.Array  # w_ap ||a_base||_2 (the authors' kind: squared)
    bonus: jax.Array  # w_succ 1[success]
    total: jax.Array  # r = distance + action_penalty + bonus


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


def reward_terms(pos_dist, ori_dist, joint_dist, base_action, success, kind: str = "mutual",
                 eps=EPS, weights=WEIGHTS) -> RewardTerms:
    """r = r_dist + w_ap * ||a_base||_2 + w_succ * 1[success] (Sec. III-B), with its terms.

    Args:
      pos_dist, ori_dist, joint_dist: (...,) distances (m, rad, rad).
      base_action: (..., 6) the hand-base part of the action.
      success: (...,) bool.
      kind: "mutual" (ours), "sum" (PPO-Sum) or "authors" (the early code's variant, whose action
        penalty is on the squared norm).
    Returns:
      RewardTerms, each (...,); `total` is the reward.
    """
    if kind == "mutual":
        dist = mutual_distance_reward(pos_dist, ori_dist, joint_dist, eps, weights)
    elif kind == "sum":
        dist = sum_distance_reward(pos_dist, ori_dist, joint_dist, eps, weights)
    elif kind == "authors":
        dist = authors_distance_reward(pos_dist, ori_dist, joint_dist, eps)
    else:
        raise ValueError(f"unknown reward kind {kind!r}; use one of {', '.join(KINDS)}")
    psi_p, psi_o, psi_j = _normalized(pos_dist, ori_dist, joint_dist, eps)
    action_norm = jnp.linalg.norm(base_action, axis=-1)
    if kind == "authors":
        action_norm = action_norm**2
    action = ACTION_PENALTY_WEIGHT * action_norm
    bonus = SUCCESS_WEIGHT * success.astype(dist.dtype)
    return RewardTerms(psi_pos=psi_p, psi_ori=psi_o, psi_joint=psi_j,
                       psi_min=jnp.minimum(jnp.minimum(psi_p, psi_o), psi_j), distance=dist,
                       action_penalty=action, bonus=bonus, total=dist + action + bonus)


def total_reward(pos_dist, ori_dist, joint_dist, base_action, success, kind: str = "mutual",
                 eps=EPS, weights=WEIGHTS):
    """r = r_dist + w_ap * ||a_base||_2 + w_succ * 1[success] (Sec. III-B): reward_terms' total, (...,)."""
    return reward_terms(pos_dist, ori_dist, joint_dist, base_action, success, kind, eps, weights).total


def action_rate_penalty(action, prev_action, coef):
    """-coef * ||a_t - a_{t-1}||_2^2 over every action dimension (26: the hand base's and the hand's). Ours, not
    the paper's, whose only action term is w_ap on the hand base: it has a teacher change its action smoothly
    from step to step, so that a student can imitate it; coef 0 (the default) is the paper's reward.

    Args:
      action, prev_action: (..., A) this step's and the previous step's executed actions.
      coef: () or (...,) the weight, >= 0.
    Returns:
      (...,) the term as it is added to the reward (<= 0).
    """
    return -coef * action_change(action, prev_action)


def action_change(action, prev_action):
    """||a_t - a_{t-1}||_2^2 over the last axis: what action_rate_penalty weighs."""
    return jnp.sum((action - prev_action) ** 2, axis=-1)
