"""Load a policy trained by ``flexmas-train`` and run it on the plain env: :func:`load_trained`.

>>> from training.policy import load_trained                     # doctest: +SKIP
>>> pol = load_trained("runs/ppo_trigger")                       # doctest: +SKIP
>>> venv = flexmas_env.vector_env(10, **pol.env_kwargs)          # doctest: +SKIP
>>> obs, _ = venv.reset_arrays(seed=range(1000, 1010))           # doctest: +SKIP
>>> pol.reset_batch(10); actions = pol.act(obs)                  # (10, N, 4) env actions

A :class:`TrainedPolicy` acts on the observations of the **plain** env
(:func:`flexmas_env.vector_env` / :func:`flexmas_env.parallel_env` built with
:attr:`TrainedPolicy.env_kwargs`) and returns the env's own actions
``[command1, command2, flag1, flag2]``. Inside it does what the training env did
around the network:

1. the mode's logic (:mod:`flexmas_env.learning.modes`): in ``trigger``, ``residual`` and
   ``safe-trigger`` the paper's command law (26)-(28) computes ``v_k, s_k`` from the
   observation, the extended observation gets the mode's extra entries, the
   network's action decides the transmissions (and the residual correction), the
   command is held between transmissions and the adaptive laws advance -- the
   steps of :meth:`flexmas_env.learning.modes.ModeVectorEnv.step_arrays`, in its order
   (``threshold``, ``residual`` and ``schedule``: the tuned or co-designed rule, its
   thresholds and, in ``schedule``, the law's knobs set by the network's action, taken
   once per decision interval); ``full`` passes the network's action through;
2. the saved observation normalization (:mod:`training.normalize`), frozen;
3. the network, deterministically (SB3 ``predict``; PPO's actions clipped to the
   action space as SB3 does).

**How the mode logic is integrated.** :class:`flexmas_env.learning.modes.ModeVectorEnv` owns
the env it wraps (it steps it), while an evaluator such as
:func:`flexmas_env.analysis.rollout.rollout_batch` steps the env itself and only asks the
policy for actions. Both drive the one implementation of a mode's decisions,
:class:`flexmas_env.learning.decisions.ModeLogic` (one :class:`~flexmas_env.reference.CommandLaw`
and the held command per copy; importable from here too): the wrapper at every
sample of the env it steps, the policy through ``ModeLogic.observe`` and
``ModeLogic.decide``, built from a ``ModeVectorEnv`` template of one copy so the
options, scales, bounds and the law's gains and variant are the wrapper's own.
``tests/training/test_train_cli.py`` checks that the two agree bit for bit (extended
observations and env actions) over episodes with autoresets. A copy restarts its law
and hold when its observation's ``time`` entry is 0 (the first sample of an episode),
as the wrapper does on autoreset.

**Sampling.** The policy decides once per env step of the env it was trained on:
:attr:`TrainedPolicy.frame_skip` and :attr:`TrainedPolicy.sample_time` (the env
kwargs' ``frame_skip``, ``dt``). :meth:`TrainedPolicy.check_env` refuses an env of
another sample time or observation layout.

**Security.** A stable-baselines3 ``.zip`` holds cloudpickled objects, and SB3's own
``load`` unpickles them, which runs whatever code they carry. :func:`load_trained`
reads only the file you name (or ``model.zip`` in the folder you name) and by
default does **not** unpickle anything: each pickled entry of the archive is
replaced by the value the run's ``config.json`` implies (the policy class, spaces,
``policy_kwargs``; placeholders for the training-only entries), and the weights are
read by ``torch.load(weights_only=True)``. The resulting model predicts; it is not
meant for further training (resume with ``flexmas-train --resume``). Pass
``trust_pickles=True`` to use SB3's ordinary ``load`` (a model you trust that the
pickle-free path cannot rebuild).
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import flexmas_env
from baselines.policy_specs import first_zip_entry
from flexmas_env.learning.decisions import ModeLogic
from flexmas_env.learning.modes import make_mode_env
from training.normalize import ObsNormalizer, load_stats, stats_path

__all__ = [
    "TrainedPolicy",
    "load_trained",
    "load_model",
    "CONFIG_NAME",
]

CONFIG_NAME = "config.json"
_MAX_DATA_BYTES = 16 * 2**20


def make_template(mode: str, mode_options: Mapping[str, Any], env_kwargs: Mapping[str, Any]):
    """A one-copy :class:`~flexmas_env.learning.modes.ModeVectorEnv` of the run (spaces, scales,
    law)."""
    return make_mode_env(mode, 1, "next_step", dict(mode_options), **dict(env_kwargs))


# ------------------------------------------------------------------ loading the model
def _zip_damage(path: Path, exc: BaseException) -> str:
    """The one-line message of a model file that :mod:`zipfile` refused with ``exc``:
    empty, not a zip archive at all, truncated (its end, the archive's directory, is
    missing: a copy or a write cut short) or damaged inside."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as err:
        return f"{path}: cannot read it: {err.strerror or err}"
    if size == 0:
        return f"{path}: empty (0 bytes): truncated, or never written"
    if head != b"PK\x03\x04":
        return f"{path} is not a stable-baselines3 model: not a zip archive ({size} bytes)"
    if "not a zip file" in str(exc) or isinstance(exc, _NoDirectory):
        return (
            f"{path}: truncated ({size} bytes; the end of its zip archive is missing): "
            "a copy or a write cut short"
        )
    return f"{path}: a damaged zip archive ({size} bytes: {str(exc).splitlines()[0]})"


class _NoDirectory(zipfile.BadZipFile):
    """An SB3 archive (its first entry is ``data``) whose directory lists no ``data``: the
    directory found is the one of ``policy.pth``'s own inner archive, the outer one is
    cut off."""


def _read_data(path: Path) -> dict[str, Any]:
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "data" not in names and first_zip_entry(path) == b"data":
                raise _NoDirectory("the archive's directory is missing")
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(f"{path} is not a stable-baselines3 model (no data/policy.pth)")
            if zf.getinfo("data").file_size > _MAX_DATA_BYTES:
                raise ValueError(f"{path}: its data entry is implausibly large")
            data = json.loads(zf.read("data"))
    except zipfile.BadZipFile as exc:
        raise ValueError(_zip_damage(path, exc)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a stable-baselines3 model: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not a stable-baselines3 model")
    return data


def _saved_shape(data: Mapping[str, Any], key: str) -> tuple[int, ...] | None:
    """The shape of a space the model was saved with (its readable ``_shape``), or None."""
    space = data.get(key)
    shape = space.get("_shape") if isinstance(space, dict) else None
    if not isinstance(shape, list) or not all(isinstance(d, int) for d in shape):
        return None
    return tuple(shape)


def _check_shapes(
    path: Path, data: Mapping[str, Any], config: Mapping[str, Any], obs: Any, act: Any
) -> None:
    """``ValueError`` (one line, both shapes) if the model was saved for other spaces than
    the run's config gives: a model of another mode (or env) than ``config.json`` says."""
    saved = (_saved_shape(data, "observation_space"), _saved_shape(data, "action_space"))
    want = (tuple(obs.shape), tuple(act.shape))
    if None in saved or saved == want:
        return
    mode = config.get("mode")
    which = f"mode {mode!r}" if isinstance(mode, str) else "the mode"
    raise ValueError(
        f"{path}: a model of another mode than {which} of the run's {CONFIG_NAME}: it takes "
        f"observations of shape {saved[0]} and gives actions of shape {saved[1]}, "
        f"{which} takes {want[0]} and gives {want[1]}"
    )


_SIZE_MISMATCH = re.compile(
    r"size mismatch for (\S+): copying a param with shape torch\.Size\((\[[^]]*\])\) from "
    r"checkpoint, the shape in current model is torch\.Size\((\[[^]]*\])\)"
)


def _load_error(path: Path, algo: str, exc: BaseException) -> str:
    """The one line of a model that SB3 could not load: a truncated or damaged zip, the
    first weight whose shape differs from the config's network, or the first line."""
    text = str(exc)
    for e in (exc, exc.__cause__):
        if isinstance(e, zipfile.BadZipFile):
            return _zip_damage(path, e)
    m = _SIZE_MISMATCH.search(text)
    if m:
        return (
            f"{path}: its weights do not fit the network of the run's {CONFIG_NAME} "
            f"(policy_kwargs): {m[1]} is {m[2]} in the file, {m[3]} for the config"
        )
    lines = [x.strip() for x in text.splitlines() if x.strip()]
    if lines and lines[0].startswith("Error(s) in loading state_dict") and len(lines) > 1:
        return f"{path}: its weights do not fit the run's {CONFIG_NAME}: {lines[1]}"
    msg = lines[0] if lines else type(exc).__name__
    return f"cannot load the {algo.upper()} model {path}: {msg}"


def translate_policy_kwargs(policy_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The config's ``policy_kwargs`` for SB3 (``activation_fn`` by name -> the torch class)."""
    kw = dict(policy_kwargs)
    if "activation_fn" in kw:
        import torch.nn as nn

        names = {
            "tanh": nn.Tanh,
            "relu": nn.ReLU,
            "elu": nn.ELU,
            "leaky_relu": nn.LeakyReLU,
            "gelu": nn.GELU,
            "silu": nn.SiLU,
        }
        kw["activation_fn"] = names[kw["activation_fn"]]
    if isinstance(kw.get("net_arch"), dict):
        kw["net_arch"] = {k: list(v) for k, v in kw["net_arch"].items()}
    return kw


def load_model(
    path: str | Path,
    algo: str,
    config: Mapping[str, Any],
    observation_space: Any,
    action_space: Any,
    trust_pickles: bool = False,
) -> Any:
    """Load an SB3 PPO/SAC model from exactly ``path`` on the CPU (one torch thread).

    Without ``trust_pickles`` no pickled entry of the archive is unpickled (module
    docstring): they are replaced by ``custom_objects`` built from ``config`` and
    the given spaces.

    Raises
    ------
    ValueError
        One line: the file is truncated or not a zip archive; the model was saved for
        other spaces than the given ones (another mode than ``config["mode"]``: both
        shapes); its weights do not fit the config's network (the first that differs).
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    cls: Any = {"ppo": PPO, "sac": SAC}[algo]
    path = Path(path)
    custom = None
    data = _read_data(path)  # JSON, no pickle
    _check_shapes(path, data, config, observation_space, action_space)
    if not trust_pickles:
        custom = {}
        algo_kwargs = dict(config.get("algo_kwargs", {}))
        for key, val in data.items():
            if not (isinstance(val, dict) and ":serialized:" in val):
                continue
            if key == "policy_class":
                custom[key] = cls.policy_aliases["MlpPolicy"]
            elif key == "observation_space":
                custom[key] = observation_space
            elif key == "action_space":
                custom[key] = action_space
            elif key == "policy_kwargs":
                kw = translate_policy_kwargs(config.get("policy_kwargs", {}))
                if algo == "sac":
                    kw.setdefault("use_sde", bool(data.get("use_sde", False)))
                custom[key] = kw
            elif key in ("learning_rate", "lr_schedule", "clip_range"):
                custom[key] = 0.0  # inference only: no optimizer step is taken
            elif key == "train_freq":
                tf = algo_kwargs.get("train_freq", 1)
                custom[key] = tuple(tf) if isinstance(tf, list) else tf
            else:  # buffers, last observations, episode infos: training-only state
                custom[key] = None
    try:
        with open(path, "rb") as fh:  # an open file: SB3 never tries another name
            return cls.load(fh, device="cpu", custom_objects=custom)
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        raise ValueError(_load_error(path, algo, exc)) from None


# ---------------------------------------------------------------------- the policy
class TrainedPolicy:
    """A trained parameter-shared SB3 policy acting on the plain env (module docstring).

    Build it with :func:`load_trained`, or from a model in memory (the evaluation
    callback does) with the run's config and a :class:`~training.normalize.ObsNormalizer`.

    Batched protocol (:func:`flexmas_env.analysis.rollout.rollout_batch`): :meth:`reset_batch`
    then :meth:`act` per step. Single-env protocol (:func:`flexmas_env.analysis.rollout.rollout`,
    ``flexmas-eval``): :meth:`reset` then ``policy(obs_dict) -> action dict``.

    Attributes
    ----------
    config : dict
        The run's resolved config (``config.json``).
    algo, mode : str
    env_kwargs, mode_options : dict
        What the policy was trained with; build the env with ``env_kwargs``.
    frame_skip : int
        Physics steps per decision (the env kwargs'); :attr:`sample_time` [s].
    model : stable_baselines3 PPO or SAC
    normalizer : ObsNormalizer
    n_agents, obs_dim, mode_obs_dim, mode_action_dim : int
        ``N``; the plain observation length ``D``; the network's input ``D'`` and
        output ``A`` lengths.
    last_mode_action : ndarray (B, N, A) or None
        The network's action of the last :meth:`act` (for inspection).
    continuous_command, held_command : ndarray (B, N, 2), or (N, 2) in the dict protocol
        Modes with a command law only (``hasattr`` is False in ``full``): the law's raw
        ``v_k`` of the last decision and the held command after it, which
        :func:`flexmas_env.analysis.rollout.rollout` / ``rollout_batch`` record.
    """

    def __init__(
        self,
        model: Any,
        config: Mapping[str, Any],
        normalizer: ObsNormalizer | None = None,
        deterministic: bool = True,
        template: Any = None,
    ) -> None:
        self.model = model
        self.config = dict(config)
        self.algo = str(config.get("algo", "ppo"))
        self.mode = str(config.get("mode", "full"))
        self.env_kwargs = dict(config.get("env_kwargs", {}))
        self.mode_options = dict(config.get("mode_options", {}))
        self.normalizer = normalizer if normalizer is not None else ObsNormalizer(None)
        self.deterministic = bool(deterministic)
        self._fast_mean = False
        if self.deterministic and model is not None:
            from stable_baselines3.common.distributions import DiagGaussianDistribution
            from stable_baselines3.common.policies import ActorCriticPolicy

            pol = model.policy
            self._fast_mean = isinstance(pol, ActorCriticPolicy) and (
                type(pol.action_dist) is DiagGaussianDistribution
            )
        if template is None:
            template = make_template(self.mode, self.mode_options, self.env_kwargs)
        self.logic = ModeLogic(template)
        self.agents = tuple(template.possible_agents)
        self.n_agents = template.n_agents
        self.obs_dim = self.logic.D
        self.mode_obs_dim = self.logic.obs_dim
        self.mode_action_dim = self.logic.act_dim
        self.frame_skip = int(template.frame_skip)
        self.sample_time = float(template.sample_time)
        self.observation_names = tuple(template.venv.observation_names)
        self.mode_observation_space = template.single_observation_space(self.agents[0])
        self.mode_action_space = template.single_action_space(self.agents[0])
        self.last_mode_action: np.ndarray | None = None
        self._single = False
        self.batch_size = 0
        template.close()
        n_in = getattr(getattr(model, "observation_space", None), "shape", None)
        if n_in is not None and tuple(n_in) != (self.mode_obs_dim,):
            raise ValueError(
                f"the model takes observations of shape {tuple(n_in)}, mode {self.mode!r} on the "
                f"run's env gives ({self.mode_obs_dim},)"
            )

    def fresh(self) -> TrainedPolicy:
        """A new policy on the same model and normalization (its own law, hold and batch):
        one per episode of ``flexmas-eval``, the model loaded once."""
        return TrainedPolicy(self.model, self.config, self.normalizer, self.deterministic)

    # -------------------------------------------------------------------- envs
    def make_env(self, **overrides: Any):
        """``flexmas_env.parallel_env(**env_kwargs, **overrides)``: the env it was trained on."""
        return flexmas_env.parallel_env(**{**self.env_kwargs, **overrides})

    def make_vector_env(self, num_envs: int, autoreset_mode: str = "next_step", **overrides: Any):
        """``flexmas_env.vector_env(num_envs, autoreset_mode, **env_kwargs, **overrides)``."""
        return flexmas_env.vector_env(
            num_envs, autoreset_mode=autoreset_mode, **{**self.env_kwargs, **overrides}
        )

    def check_env(self, env: Any) -> None:
        """Raise ``ValueError`` if ``env`` (single or vector) is not one this policy can drive:
        another sample time, agent set or observation layout than the training env's."""
        st = float(env.sample_time)
        if not np.isclose(st, self.sample_time, rtol=1e-9, atol=0.0):
            raise ValueError(
                f"the policy decides every {self.sample_time:g} s (frame_skip {self.frame_skip}); "
                f"the env steps {st:g} s: build it with the policy's env_kwargs"
            )
        if tuple(env.possible_agents) != self.agents:
            raise ValueError(f"the env's agents {list(env.possible_agents)} are not the policy's")
        if tuple(env.observation_names) != self.observation_names:
            raise ValueError(
                "the env's observation layout is not the one the policy was trained on"
            )

    # ------------------------------------------------------------------ batched
    def reset_batch(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        """Start ``B`` episodes (one per copy); ``seeds`` are unused (a deterministic policy)."""
        B = int(batch_size)
        if B < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        self.logic.reset(B)
        self.batch_size = B
        self._single = False
        self.last_mode_action = None

    def mode_observation(self, obs: np.ndarray) -> np.ndarray:
        """The observations the network sees before normalization: ``(B, N, D')``.

        Advances the mode's law state like :meth:`act` does (steps 1-2 of a sample);
        use :meth:`act` for acting.
        """
        return self.logic.observe(self._check_obs(obs))

    def _check_obs(self, obs: Any) -> np.ndarray:
        if self.batch_size == 0:
            raise RuntimeError("call reset_batch(B) (or reset()) before act()")
        obs = np.asarray(obs)
        shape = (self.batch_size, self.n_agents, self.obs_dim)
        if obs.shape != shape:
            raise ValueError(f"observations must have shape {shape} (B, N, D), got {obs.shape}")
        return obs

    def predict(self, mode_obs: np.ndarray) -> np.ndarray:
        """The network's action ``(B, N, A)`` on extended observations ``(B, N, D')``:
        normalization, then what SB3's ``predict`` computes (rows are the ``B * N``
        agent-copies).

        The same torch operations as ``model.predict(z, deterministic)`` (equal bit for
        bit, ``tests/training/test_train_cli.py``) without its per-call overhead (switching
        the network's training mode, building a distribution): PPO's deterministic
        action is the Gaussian's mean, clipped to the action space; SAC's the
        squashed mean, rescaled to the action space.
        """
        import torch
        from stable_baselines3.common.policies import BasePolicy

        B, N, Dp = mode_obs.shape
        z = self.normalizer(mode_obs.reshape(B * N, Dp))
        pol = self.model.policy
        if pol.training:
            pol.set_training_mode(False)
        with torch.no_grad():
            x = torch.as_tensor(z)
            if self._fast_mean:
                # ActorCriticPolicy.get_distribution(x).mode(): the mean
                feats = BasePolicy.extract_features(pol, x, pol.pi_features_extractor)
                act = pol.action_net(pol.mlp_extractor.forward_actor(feats))
            else:
                act = pol._predict(x, deterministic=self.deterministic)
        a = act.cpu().numpy().reshape((-1, *pol.action_space.shape))
        if pol.squash_output:
            a = pol.unscale_action(a)
        else:
            a = np.clip(a, pol.action_space.low, pol.action_space.high)
        return np.asarray(a, dtype=np.float32).reshape(B, N, -1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Env actions ``(B, N, 4)`` float32 for the plain env's observations ``(B, N, D)``."""
        mode_obs = self.logic.observe(self._check_obs(obs))
        if not self.logic.due.any():  # a rule mode between decisions: the held action
            return self.logic.decide(None)
        a = self.predict(mode_obs)
        self.last_mode_action = a
        return self.logic.decide(a)

    # ------------------------------------------------------------- single env
    def reset(self, seed: int | None = None) -> None:
        """Start one episode of a single env (the dict protocol); ``seed`` is unused."""
        self.reset_batch(1)
        self._single = True

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``{agent: obs (D,)}`` -> ``{agent: action (4,) float32}`` (after :meth:`reset`)."""
        if self.batch_size != 1 or not self._single:
            self.reset()
        obs = np.stack([np.asarray(observations[a]) for a in self.agents])[None]
        act = self.act(obs)[0]
        return {a: act[i] for i, a in enumerate(self.agents)}

    # ----------------------------------------------------- recorded by rollout
    def __getattr__(self, name: str) -> Any:
        # continuous_command / held_command exist only with a command law (hasattr is
        # how flexmas_env.analysis.rollout decides to record them)
        if name in ("continuous_command", "held_command"):
            logic = self.__dict__.get("logic")
            if logic is None or logic.law is None:
                raise AttributeError(name)
            if self.__dict__.get("batch_size", 0) == 0:
                return np.zeros((self.n_agents, 2))
            val = logic.law_command if name == "continuous_command" else logic.held_command
            return val[0] if self.__dict__.get("_single") else val
        raise AttributeError(name)

    def __repr__(self) -> str:
        return (
            f"TrainedPolicy(algo={self.algo!r}, mode={self.mode!r}, frame_skip={self.frame_skip}, "
            f"n_agents={self.n_agents})"
        )


def _find(path: str | Path) -> tuple[Path, Path]:
    """(model file, run folder) of a run folder or a model ``.zip``."""
    p = Path(path).expanduser()
    if p.is_dir():
        model = p / "model.zip"
        if not model.is_file():
            raise ValueError(f"{path}: the folder holds no model.zip")
        return model, p
    if not p.is_file():
        raise ValueError(f"{path}: no such model file or run folder")
    folder = p.parent
    if not (folder / CONFIG_NAME).is_file() and (folder.parent / CONFIG_NAME).is_file():
        folder = folder.parent  # a checkpoint in DIR/checkpoints/
    return p, folder


def read_config(folder: str | Path) -> dict[str, Any]:
    """The run's ``config.json`` (a dict; ``ValueError`` if missing or not an object)."""
    cfg_path = Path(folder) / CONFIG_NAME
    try:
        cfg = json.loads(cfg_path.read_text())
    except FileNotFoundError:
        raise ValueError(
            f"{cfg_path}: no config.json (the run's config) beside the model"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{cfg_path}: cannot read it: {exc}") from None
    if not isinstance(cfg, dict):
        raise ValueError(f"{cfg_path} must hold a JSON object")
    return cfg


def load_trained(
    path: str | Path, deterministic: bool = True, trust_pickles: bool = False
) -> TrainedPolicy:
    """The policy of a ``flexmas-train`` run: ``path`` is the run folder or a model ``.zip``.

    Reads ``config.json`` of the run folder (for a checkpoint in ``DIR/checkpoints/``:
    ``DIR/config.json``), the normalization statistics beside the model
    (:func:`training.normalize.stats_path`: ``model.zip`` -> ``vecnormalize.npz``;
    required when the run normalized observations) and the model itself, only from
    the file named. No pickle is unpickled unless ``trust_pickles`` (module docstring:
    SB3's own loading runs the code an archive carries).

    A run folder of the older ``training.train`` (a ``config.json`` without ``mode``)
    loads as mode ``full`` without normalization.

    Raises
    ------
    ValueError
        One line: a missing or unreadable file, a config that does not fit the model.
    """
    model_path, folder = _find(path)
    cfg = read_config(folder)
    algo = str(cfg.get("algo", "ppo")).lower()
    if algo not in ("ppo", "sac"):
        raise ValueError(f"{folder / CONFIG_NAME}: algo {algo!r} is not ppo or sac")
    cfg.setdefault("mode", "full")
    cfg.setdefault("env_kwargs", {})
    cfg.setdefault("mode_options", {})
    normalize = cfg.get("normalize", {"norm_obs": False})
    spath = stats_path(model_path)
    if spath.is_file():
        normalizer = ObsNormalizer(load_stats(spath))
    elif normalize.get("norm_obs", False):
        raise ValueError(
            f"{spath}: missing (the run normalized its observations; the statistics belong "
            f"beside {model_path.name})"
        )
    else:
        normalizer = ObsNormalizer(None)
    try:
        template = make_template(cfg["mode"], cfg["mode_options"], cfg["env_kwargs"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{folder / CONFIG_NAME}: {str(exc).splitlines()[0]}") from None
    agent = template.possible_agents[0]
    obs_space = template.single_observation_space(agent)
    act_space = template.single_action_space(agent)
    if normalizer.enabled and normalizer.mean.shape != obs_space.shape:
        raise ValueError(
            f"{spath}: statistics for observations of length {normalizer.mean.shape[0]}, the "
            f"run's mode {cfg['mode']!r} gives {obs_space.shape[0]}"
        )
    model = load_model(model_path, algo, cfg, obs_space, act_space, trust_pickles=trust_pickles)
    return TrainedPolicy(model, cfg, normalizer, deterministic=deterministic, template=template)
