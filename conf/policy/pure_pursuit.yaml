# Pure pursuit on the true pose (oracle reference). schema: PurePursuitPolicyConfig
defaults:
  - pure_pursuit_schema
  - _self_
label: PP
lookahead: 0.35      # m along the centre waypoints (choice)
speed: null          # m/s; null = the run's max speed
localization:
  enabled: false     # true: the AMCL-like pose error of the MPC baseline
