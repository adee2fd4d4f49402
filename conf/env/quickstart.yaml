# @package _global_
# The default of `hd train`: dmc/cartpole_swingup from proprio state, sized to finish in under an hour
# on 2 CPU cores. A random policy scores about 30-50 here; the measured default run is in the README.
# Paper-scale settings (agent.size=s, 32x32 latents, batch 16x64, train ratio 512) are one override away:
#   hd train env=dmc/cartpole_swingup env.obs=state
defaults:
  - /env/dmc/cartpole_swingup@env
  - _self_
# At this size an update is overhead-bound: a second torch thread buys nothing
# (hd bench --compare threads=1,2 gave 1.05x slower), and one thread leaves a core to the env worker.
threads: 1
env:
  obs: state
agent:
  size: xs
  stoch: 16
  classes: 16
  precision: auto
  model_opt: {lr: 3.0e-4}
  actor_opt: {lr: 8.0e-5}
  critic_opt: {lr: 8.0e-5}
train:
  batch_length: 32
  train_ratio: 128
budget:
  frames: 50000
  prefill: 5000
  eval_every: 5000
  eval_episodes: 5
  log_every: 2000
  checkpoint_every: 10000
