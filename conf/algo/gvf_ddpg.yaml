# GVF-DDPG (appendix B, Algorithm 1): DDPG on psi = [GVF predictions of alpha, beta at five
# horizons, last action, speed]. Schema: gvfrl.agents.ddpg_config.DDPGAlgoConfig.
defaults:
  - ddpg_schema
  - _self_
name: gvf_ddpg
agent: gvf_ddpg
gammas: [0.0, 0.5, 0.9, 0.95, 0.97]
