"""hypersnn-codegen: HyperSNN control policies (integer spiking network + hyperdimensional
output) from training to bit-exact header-only C.

    import hypersnn_codegen as hs
    model = hs.load("examples/cartpole/snn8-hdc.pt")
    model.act(obs)      # -> int action, exactly what the exported C returns
    model.trace(obs)    # every intermediate: input_q, layer currents, spikes, query, distances
    hs.export(model, "firmware/policy", name="policy")
    hs.verify(model)    # the C against the reference: the dict `verify --json` writes
    hs.train(env="CartPole-v1", config="snn8-hdc", teacher="dqn.zip", out="policy.pt")

docs/api.md documents the API (api.py).
"""

import os as _os

# gymnasium's Box2D tasks import pygame, which would print a banner on stdout (ours is for
# tables and JSON).
_os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

__version__ = "0.1.0"


# The Python API (api.py; docs/api.md), imported on first use: `import hypersnn_codegen`
# stays instant (the CLI imports the package before parsing --help), and torch, gymnasium
# and Stable-Baselines3 load only when a function is called.
_API = ("train", "export", "verify", "evaluate", "load", "HypersnnError")


def __getattr__(name: str):
    if name in _API:
        from hypersnn_codegen import api

        return getattr(api, name)
    raise AttributeError(f"module 'hypersnn_codegen' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])


__all__ = [*_API, "__version__"]
