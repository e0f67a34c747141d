# A learned TorchRL actor (GVF-BCQ, E2E-BCQ) reading pixels/speed/last_action, writing action.
# schema: CheckpointPolicyConfig.  python -m gvfrl.evaluate policy=checkpoint policy.path=...
defaults:
  - checkpoint_schema
  - _self_
label: GVF-BCQ
path: ???            # checkpoint file
loader: null         # "module:function" -> function(path, env, device) returns the actor
device: cpu
action_key: action
torch_threads: 1
