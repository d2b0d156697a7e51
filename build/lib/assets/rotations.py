"""Quaternions (w, x, y, z, MuJoCo's order) and rotation vectors in JAX, over any leading batch axes: product,
conjugate, rotation matrix, canonical sign, uniform draws, the geodesic angle between two; and the [-1, 1] scaling
of a range (env.py's observations)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def quat_mul(a, b):
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conj(q):
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def to_unit_range(x, lo, hi):
    """x scaled from [lo, hi] to [-1, 1] (joint positions and targets in the observations, authors' code)."""
    return 2 * (x - lo) / (hi - lo) - 1


def quat_canonical(q):
    """q with w >= 0: q and -q are one rotation, and a network that sees both must learn the pair."""
    return jnp.where(q[..., :1] < 0, -q, q)


def quat_to_mat(q):
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def quat_from_rotvec(v):
    angle = jnp.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = jnp.where(angle > 1e-9, jnp.sin(half) / jnp.maximum(angle, 1e-9), 0.5)
    return jnp.concatenate([jnp.cos(half), scale * v], axis=-1)


def rotvec_from_quat(q):
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    sin_half = jnp.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2 * jnp.arctan2(sin_half, q[..., :1])
    return jnp.where(sin_half > 1e-9, angle / jnp.maximum(sin_half, 1e-9), 2.0) * q[..., 1:]


def random_quat(key):
    """Uniform on SO(3) (a normalised 4-D Gaussian)."""
    q = jax.random.normal(key, (4,))
    return q / jnp.linalg.norm(q)


def orientation_distance(q_obj, q_goal):
    """Geodesic angle 2 asin(|vec(q_obj * conj(q_goal))|), argument clipped to 1. The authors' code
    computes this; the paper's printed formula uses one quaternion component and is garbled."""
    vec = quat_mul(q_obj, quat_conj(q_goal))[..., 1:]
    return 2.0 * jnp.arcsin(jnp.clip(jnp.linalg.norm(vec, axis=-1), 0.0, 1.0))
