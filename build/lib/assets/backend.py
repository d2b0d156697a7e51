"""MJX's backends, jax and MuJoCo Warp (impl="warp"): `mujoco.mjx` imported without its warnings where warp-lang
is not installed (env.py takes mjx from here), the refusal of impl="warp" there, MuJoCo Warp's buffer sizes and
solver warnings for a batch of envs, and the state select that leaves its per-batch buffers unbatched."""

from __future__ import annotations

import contextlib
import importlib.util
import io

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

WARP_INSTALLED = importlib.util.find_spec("warp") is not None  # warp-lang, for impl="warp" (the [warp] extra)
# mujoco.mjx prints two "Failed to import warp" lines at import where warp-lang is not installed; they say
# nothing to a run of the jax backend, and impl="warp" without warp-lang is refused in one sentence instead
with contextlib.redirect_stdout(io.StringIO()) if not WARP_INSTALLED else contextlib.nullcontext():
    from mujoco import mjx


def check_impl(impl: str) -> None:
    """Refuses impl="warp" where warp-lang is not installed, naming the install."""
    if impl == "warp" and not WARP_INSTALLED:
        raise ValueError("--impl warp needs warp-lang, which is not installed: pip install -e '.[warp]' (or use "
                         "--impl jax)")


# contacts per env that MuJoCo Warp makes room for in a scene without a contact cap (the scene's candidate pairs
# emit up to 222: assets/scene.py)
UNCAPPED_CONTACTS = 256


def quiet_solver_warnings(mx: mjx.Model) -> mjx.Model:
    """A MuJoCo Warp model that does not print a line whenever some env of a step reaches the solver's (or its
    line search's) iteration cap, as the scene's 6 iterations do under random actions (thousands of lines per
    rollout; MJX-JAX stops at the cap silently too); overflows of the contact and constraint buffers still warn."""
    from mujoco.mjx.third_party.mujoco_warp import OverflowType

    impl = mx.opt._impl
    quiet = int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=impl.replace(warn_overflow=int(impl.warn_overflow) & ~quiet)))


def warp_buffer_sizes(m: mujoco.MjModel, num_envs: int) -> dict:
    """MuJoCo Warp's buffer sizes (mjx.put_data's naconmax and njmax) for `num_envs` envs stepped in one vmapped
    call. It allocates the contacts of all the envs together and, by default, room for 48 of them in all, so a
    batch would lose contacts; here each env gets the scene's contact cap (MJX's max_contact_points numeric) and
    the constraint rows those contacts, the joint and tendon limits, friction losses and equalities can take."""
    numeric = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "max_contact_points")
    contacts = int(m.numeric_data[m.numeric_adr[numeric]]) if numeric >= 0 else UNCAPPED_CONTACTS
    condim = int(m.geom_condim.max())
    rows = condim if m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else 2 * (condim - 1)
    other = (int(m.jnt_limited.sum()) + int(m.tendon_limited.sum()) + int(np.count_nonzero(m.dof_frictionloss))
             + int(np.count_nonzero(m.tendon_frictionloss)) + 6 * m.neq)
    return {"naconmax": contacts * num_envs, "njmax": contacts * rows + other}


def select(pred: jax.Array, on_true, on_false):
    """Leaf by leaf, `on_true` where `pred` else `on_false`; a leaf that is the same array in both passes as it is
    (MJX-Warp's contact buffers are one per batch, not one per env, and must stay unbatched under vmap)."""
    return jax.tree_util.tree_map(lambda a, b: a if a is b else jnp.where(pred, a, b), on_true, on_false)
