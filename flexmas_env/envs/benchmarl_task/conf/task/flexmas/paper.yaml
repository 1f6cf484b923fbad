# BenchMARL task flexmas/paper: the paper's network (6 agents), no randomization.
#   python -m flexmas_env.envs.benchmarl_task algorithm=mappo task=flexmas/paper
defaults:
  - flexmas_paper_config
  - _self_

# Episode length in env steps: the env's truncation (max_cycles) and BenchMARL's
# evaluation rollout length. 2000 decisions of 10 ms: the paper's 20 s.
max_steps: 2000
# The options of flexmas_env.parallel_env as plain data (flexmas_env/core/plain_data.py), except the
# episode length (max_steps above) and the number of copies (BenchMARL's n_envs_per_worker).
env_config:
  scenario: paper
  frame_skip: 10
