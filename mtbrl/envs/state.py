"""An env's whole mutable state, taken mid-episode and put back exactly (stage 0's checkpoint).

`env_state(env)` holds the MuJoCo data in full (not only qpos/qvel: the solver's warm start and
the derived quantities such as body positions are part of what the next step computes from;
gymnasium's envs read `xpos` left by the previous step before they step), the env's and the
action space's random generators, and the per-episode counters of the wrapper chain (the time
limit's elapsed steps). `restore_env_state` puts it into an env made by `make_env` with the same
arguments, after which both envs give the same observations, rewards and resets bit for bit.
"""

from __future__ import annotations

import pickle

import gymnasium
import mujoco

# The wrappers' per-episode attributes (TimeLimit, OrderEnforcing); the rest of a wrapper is
# fixed at construction.
WRAPPER_COUNTERS = ("_elapsed_steps", "_has_reset")


def _layers(env: gymnasium.Env) -> list:
    chain = [env]
    while isinstance(chain[-1], gymnasium.Wrapper):
        chain.append(chain[-1].env)
    return chain


def env_state(env: gymnasium.Env) -> dict:
    """Everything `env` would change by stepping or resetting, as picklable values."""
    base = env.unwrapped
    return {
        "mjdata": pickle.dumps(base.data),
        "counters": [{k: getattr(e, k) for k in WRAPPER_COUNTERS if k in vars(e)} for e in _layers(env)],
        "np_random": base.np_random.bit_generator.state,
        "action_space": env.action_space.np_random.bit_generator.state,
    }


def checked_mjdata(env: gymnasium.Env, state: dict) -> mujoco.MjData:
    """The MuJoCo data of `state`, or ValueError where `state` cannot be `env`'s (another
    wrapper chain or model, or data this mujoco cannot read)."""
    layers = _layers(env)
    if len(layers) != len(state["counters"]):
        raise ValueError(f"env state has {len(state['counters'])} wrapper layers, this env {len(layers)}")
    try:
        saved = pickle.loads(state["mjdata"])
    except Exception as exc:  # noqa: BLE001 - any unreadable data is the same problem
        raise ValueError(f"env state's MuJoCo data is unreadable ({exc.__class__.__name__}: {exc})") from None
    data = env.unwrapped.data
    if saved.qpos.shape != data.qpos.shape or saved.qvel.shape != data.qvel.shape:
        raise ValueError("env state is of another model (qpos or qvel size differs)")
    return saved


def restore_env_state(env: gymnasium.Env, state: dict) -> None:
    """Put `env_state`'s result back into `env` (made with the same `make_env` arguments). The
    env is reset first, so that wrappers which check the first reset and step (gymnasium's
    env checker) see the order they expect; the reset's effects are then overwritten."""
    saved = checked_mjdata(env, state)
    env.reset()
    base = env.unwrapped
    layers = _layers(env)
    mujoco.mj_copyData(base.data, base.model, saved)
    for layer, counters in zip(layers, state["counters"]):
        for key, value in counters.items():
            setattr(layer, key, value)
    base.np_random.bit_generator.state = state["np_random"]
    env.action_space.np_random.bit_generator.state = state["action_space"]
