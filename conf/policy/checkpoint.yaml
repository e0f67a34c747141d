# A learned TorchRL actor (GVF-BCQ, E2E-BCQ) reading pixels/speed/last_action, writing action.
# schema: CheckpointPolicyConfig.  python -m gvfrl.evaluate policy=checkpoint policy.path=...
defaults:
  - checkpoint_schema
  - _self_
label: GVF-BCQ
path: ???            # policy.pt of python -m gvfrl.train, or a pickled TensorDictModule
loader: null         # "module:function" -> function(path, env, device) returns the actor
num_samples: null    # BCQ candidate actions per step; null = the trained value
device: auto       # auto | cpu | cuda | cuda:N (auto: CUDA when present)
action_key: action
torch_threads: 1
lowdim_predictor: null   # the oracle (lowdim_bcq) fed alpha@0, beta@0 of this predictor.pt / policy.pt instead of the truth
lowdim_predicted: null   # with lowdim_predictor: the labels taken from it, e.g. [alpha] (the others the truth); null = all
