"""HPRL's meta-policy (SPEC §7): a policy whose actions are latent programs, trained with SB3.

- `rl.hprl.meta_env`: the meta environment, batched (`MetaBatch`), as an SB3 `VecEnv`
  (`MetaVecEnv`) and as a single gymnasium env (`MetaEnv`, for `check_env`).
- `rl.hprl.decoders`: what turns latents into sub-programs (the shipped VAE by default).
- `rl.hprl.agents`: the policy network, the hyper-parameter presets and the SB3 agents.
- `rl.hprl.delayed_sac`: SB3's SAC with the authors' delayed actor and target updates.
- `rl.hprl.strategy`: `hprl-ppo` and `hprl-sac` as synthesis strategies (`karel search`).
"""

from rl.hprl.config import MetaEnvConfig
from rl.hprl.decoders import SubProgramDecoder, VaeDecoder
from rl.hprl.meta_env import MetaBatch, MetaEnv, MetaVecEnv

__all__ = ["MetaBatch", "MetaEnv", "MetaEnvConfig", "MetaVecEnv", "SubProgramDecoder", "VaeDecoder"]
