"""Hydra configs of the BenchMARL tasks: ``task/flexmas/<task>.yaml`` (on Hydra's search path
as ``pkg://flexmas_env.benchmarl_task.conf``)."""
