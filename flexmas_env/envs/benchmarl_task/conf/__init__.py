"""Hydra configs of the BenchMARL tasks: ``task/flexmas/<task>.yaml`` (on Hydra's search path
as ``pkg://flexmas_env.envs.benchmarl_task.conf``)."""
