"""BenchMARL tasks on the batched engine: ``flexmas/paper`` and ``flexmas/random``.

The ``[benchmarl]`` extra (BenchMARL 1.5.2, torchrl 0.10-0.11). Importing this package
registers the tasks with BenchMARL (its task registry and Hydra's config store); it
imports torch, torchrl and benchmarl (``import flexmas_env`` does not import it).

Run an experiment with BenchMARL's own Hydra entry point (``benchmarl.run``) through this
package's, which also puts the tasks' YAML on Hydra's search path (every BenchMARL
override works)::

    python -m flexmas_env.envs.benchmarl_task algorithm=mappo task=flexmas/paper \\
        experiment.loggers=[csv]

or from Python, as with BenchMARL's own tasks::

    from benchmarl.experiment import Experiment, ExperimentConfig
    from flexmas_env.envs.benchmarl_task import FlexMASTask

    task = FlexMASTask.PAPER.get_from_yaml()     # conf/task/flexmas/paper.yaml
    task.config["max_steps"] = 20                # a 0.2 s episode

Each task builds one :class:`~flexmas_env.envs.torchrl_env.FlexMASTorchRLEnv` with
BenchMARL's ``n_envs_per_worker`` (or ``evaluation_episodes``) copies, as BenchMARL's VMAS
tasks do: one group ``"agents"``, the global ``state`` for centralized critics (MAPPO,
MASAC, MADDPG), the info terms under ``("agents", "info")`` (BenchMARL logs their means).
The actions are continuous, so the algorithms are MAPPO, IPPO, MASAC, MADDPG, ISAC and
IDDPG (QMIX, VDN and IQL need discrete actions; BenchMARL refuses them for the task).

A task's config (``conf/task/flexmas/<task>.yaml``) holds ``max_steps``, the episode
length in env steps (the env's ``max_cycles`` and BenchMARL's evaluation rollout length),
and ``env_config``, the options of :func:`flexmas_env.parallel_env` as plain data
(:func:`flexmas_env.core.plain_data.env_kwargs_from_data`) without ``horizon`` or ``max_cycles``.
Copy ``k`` of an env BenchMARL builds with seed ``s`` starts from seed ``s + k``.
"""

from __future__ import annotations

import copy
import sys
import types
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from benchmarl.environments import task_config_registry
from benchmarl.environments.common import Task, TaskClass
from benchmarl.utils import _read_yaml_config
from torchrl.data import Composite
from torchrl.envs import EnvBase

from flexmas_env.core.plain_data import env_kwargs_from_data
from flexmas_env.envs.torchrl_env import GROUP, FlexMASTorchRLEnv

__all__ = ["FlexMASTask", "FlexMASClass", "TaskConfig", "CONF_DIR", "SEARCH_PATH", "ENV_NAME"]

#: BenchMARL's environment name: the tasks are ``flexmas/<task>``.
ENV_NAME = "flexmas"
#: The Hydra config folder of the tasks (``task/flexmas/*.yaml``).
CONF_DIR = Path(__file__).resolve().parent / "conf"
#: The folder on Hydra's search path (the entry point adds it).
SEARCH_PATH = "pkg://flexmas_env.envs.benchmarl_task.conf"
#: Options a task's ``env_config`` must not hold (the task sets them).
_TASK_SET = ("horizon", "max_cycles")


@dataclass
class TaskConfig:
    """The schema of a task's YAML (Hydra checks it: ``flexmas_<task>_config``).

    No defaults: both fields are required (a field without a default is a missing value to
    Hydra, as BenchMARL's tasks' ``= dataclasses.MISSING``).
    """

    max_steps: int
    env_config: dict[str, Any]


def check_task_config(config: dict[str, Any], where: str = "task") -> dict[str, Any]:
    """Validate a task config; return the env's keyword arguments (``max_cycles`` included).

    Raises ``ValueError`` naming the field.
    """
    unknown = sorted(set(config) - {"max_steps", "env_config"})
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; fields: max_steps, env_config")
    steps = config.get("max_steps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"{where}.max_steps: must be an integer >= 1, got {steps!r}")
    env_config = config.get("env_config") or {}
    if not isinstance(env_config, dict):
        raise ValueError(f"{where}.env_config: must be a dict, got {type(env_config).__name__}")
    bad = [k for k in _TASK_SET if k in env_config]
    if bad:
        raise ValueError(
            f"{where}.env_config: {bad} not allowed: the episode length is {where}.max_steps"
        )
    data = {**_plain(env_config), "max_cycles": steps}
    try:
        return env_kwargs_from_data(data)
    except ValueError as exc:
        raise ValueError(f"{where}.{exc}") from None


def _plain(value: Any) -> Any:
    """An OmegaConf container (Hydra's config) as plain dicts and lists."""
    try:
        from omegaconf import OmegaConf
    except ImportError:
        return value
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


class FlexMASClass(TaskClass):
    """A ``flexmas/<task>``: :class:`FlexMASTorchRLEnv` with BenchMARL's number of copies."""

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], FlexMASTorchRLEnv]:
        if not continuous_actions:
            raise ValueError(f"{ENV_NAME}/{self.name.lower()}: the actions are continuous only")
        kwargs = check_task_config(self.config, f"{ENV_NAME}/{self.name.lower()}")
        kwargs = copy.deepcopy(kwargs)
        return lambda: FlexMASTorchRLEnv(num_envs, seed=seed, device=device, **kwargs)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return self.config.get("env_config", {}).get("render_mode") == "rgb_array"

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["max_steps"])

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return dict(env.group_map)

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "info")]
        del spec["state"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "observation")]
        del spec["state"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME


class FlexMASTask(Task):
    """The BenchMARL tasks of flexmas_env (configs in ``conf/task/flexmas/``)."""

    PAPER = None
    RANDOM = None

    @staticmethod
    def associated_class() -> type[FlexMASClass]:
        return FlexMASClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with its config from ``path`` (default: the YAML shipped here)."""
        if path is None:
            path = str(CONF_DIR / "task" / ENV_NAME / f"{self.name.lower()}.yaml")
        config = TaskConfig(**_read_yaml_config(path)).__dict__
        return self.get_task(config=config)


def _tasks() -> list[Any]:
    """The members of :class:`FlexMASTask` (BenchMARL's ``Task`` is an ``Enum``; without
    BenchMARL's types the type checker does not know the class is iterable)."""
    return list(cast(Iterable[Any], FlexMASTask))


def register() -> None:
    """Register the tasks with BenchMARL (its task registry, Hydra's config store).

    Idempotent; done on import.
    """
    for task in _tasks():
        name = f"{ENV_NAME}/{task.name.lower()}"
        task_config_registry[name] = task
    # BenchMARL type-checks a task's config with the ``TaskConfig`` of the module
    # ``benchmarl.environments.<env>.<task>`` (and warns when there is none): these modules.
    parent = f"benchmarl.environments.{ENV_NAME}"
    if parent not in sys.modules:
        pkg = types.ModuleType(parent, "flexmas_env's BenchMARL tasks (envs.benchmarl_task)")
        pkg.__path__ = []
        sys.modules[parent] = pkg
    for task in _tasks():
        mod = types.ModuleType(f"{parent}.{task.name.lower()}", "The schema of the task's YAML.")
        vars(mod)["TaskConfig"] = TaskConfig
        sys.modules[mod.__name__] = mod
    try:
        from hydra.core.config_store import ConfigStore
    except ImportError:  # BenchMARL runs without Hydra too
        return
    cs = ConfigStore.instance()
    for task in _tasks():
        cs.store(name=f"{ENV_NAME}_{task.name.lower()}_config", group="task", node=TaskConfig)


register()
