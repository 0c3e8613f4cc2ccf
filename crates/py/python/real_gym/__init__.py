"""The `real` project's environments for Python: the closed-loop deep-brain-stimulation gym
on the basal-ganglia model (So et al. 2012) and N-Chain, as Gymnasium environments, and the
basal-ganglia simulator itself (`real_gym.bgm`). The simulation is the Rust of the `real`
workspace (crate `real-env`), compiled into `real_gym._core`.

Importing the package registers::

    gymnasium.make("real/DBS-v0", stimulation_cost=0.13)     # real_gym.DbsEnv
    gymnasium.make_vec("real/DBS-v0", num_envs=16)           # real_gym.DbsVectorEnv
    gymnasium.make("real/NChain-v0", n=25)                   # real_gym.NChainEnv
"""

import gymnasium

from . import bgm
from .dbs import DbsEnv, DbsVectorEnv, beta_reference, default_cache_dir
from .nchain import NChainEnv

__all__ = [
    "DbsEnv",
    "DbsVectorEnv",
    "NChainEnv",
    "beta_reference",
    "bgm",
    "default_cache_dir",
]

# Registered once per process (a re-import must not warn about overriding the ids).
if "real/DBS-v0" not in gymnasium.registry:
    gymnasium.register(
        id="real/DBS-v0",
        entry_point="real_gym.dbs:DbsEnv",
        vector_entry_point="real_gym.dbs:DbsVectorEnv",
    )
if "real/NChain-v0" not in gymnasium.registry:
    gymnasium.register(id="real/NChain-v0", entry_point="real_gym.nchain:NChainEnv")
