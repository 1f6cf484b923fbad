# BenchMARL task flexmas/random: the paper's network with the randomized starts of the
# README (initial angles and deflections, +-10 % parameters, random disturbance phases),
# drawn per copy from its seed.
#   python -m flexmas_env.envs.benchmarl_task algorithm=mappo task=flexmas/random
defaults:
  - flexmas_random_config
  - _self_

# Episode length in env steps: the env's truncation (max_cycles) and BenchMARL's
# evaluation rollout length. 2000 decisions of 10 ms: the paper's 20 s.
max_steps: 2000
# The options of flexmas_env.parallel_env as plain data (flexmas_env/core/plain_data.py), except the
# episode length (max_steps above) and the number of copies (BenchMARL's n_envs_per_worker).
env_config:
  scenario: paper
  frame_skip: 10
  init_angle: 0.2
  init_deflection: 0.01
  param_spread: 10.0
  randomize_disturbance_phase: true
