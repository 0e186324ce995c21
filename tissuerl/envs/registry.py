"""Named tasks, as Gymnasium registers envs: ``make(name, **overrides)`` and ``list_tasks()``.

A task is a backend class (a :class:`~tissuerl.envs.TaskEnv` subclass taking ``config`` as its
first argument) and its frozen configuration. ``make`` splits the overrides: the names of
configuration fields replace those fields (``dataclasses.replace``), the rest go to the env's
constructor (``seed``, ``batch_size``, ``obs_source``, ``from_pixels``, ...).

Examples:
    >>> import tissuerl
    >>> "paper" in tissuerl.list_tasks()
    True
    >>> env = tissuerl.make("paper", seed=0, workspace_half_px=40.0)  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping
from typing import Any

from torchrl.envs import EnvBase

from tissuerl.registry import Registry

__all__ = ["TaskEntry", "UnknownTaskError", "list_tasks", "make", "register_task", "task_entry"]


class UnknownTaskError(KeyError):
    """No task is registered under that name."""


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """A registered task.

    Args:
        name: the registry key (``--task NAME``).
        env: the backend class, or any callable ``(config, **kwargs) -> EnvBase``.
        config: the task's frozen configuration (a dataclass).
        description: one line for listings and ``--help``.
        env_kwargs: the task's own defaults for the env's options (e.g. ``obs_source``),
            under the caller's overrides.
        demo_task: the task whose configuration records the default (scripted)
            demonstrations, when not this one (e.g. the same tissue seen by another camera).
        planner: the registered planner that suits the task best, the default of
            ``examples/mbrl_raven.py --planner`` on it (the paper's random shooting, or e.g.
            ``"gaussian-cem"`` on the 3-D tasks).
    """

    name: str
    env: Callable[..., EnvBase]
    config: Any
    description: str = ""
    env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    demo_task: str | None = None
    planner: str = "random"

    def demo_config(self) -> Any:
        """The configuration the default demonstrations of this task are recorded with."""
        return self.config if self.demo_task is None else task_entry(self.demo_task).config

    def make_config(self, **fields: Any) -> Any:
        """The task's configuration with some fields replaced."""
        return dataclasses.replace(self.config, **fields) if fields else self.config

    def takes(self, option: str) -> bool:
        """Whether the task's backend takes the env option ``option`` (e.g. ``num_threads``,
        which the 2-D MuJoCo backend has and the stereo one does not)."""
        params, takes_any = _keywords(self.env)
        return option in params or takes_any


_TASKS: Registry[TaskEntry] = Registry("task", UnknownTaskError, "tissuerl.register_task")


def register_task(
    name: str,
    *,
    config: Any,
    env: Callable[..., EnvBase] | None = None,
    description: str = "",
    env_kwargs: Mapping[str, Any] | None = None,
    demo_task: str | None = None,
    planner: str = "random",
    overwrite: bool = False,
) -> TaskEntry:
    """Register a task under ``name``.

    Args:
        name: the task's name.
        config: its frozen dataclass configuration.
        env: the backend class (default :class:`~tissuerl.envs.TissueEnv`).
        description: one line shown by listings.
        env_kwargs: defaults for the env's options (``make``'s overrides win).
        demo_task: the registered task whose configuration records this task's default
            demonstrations (default: this task's own).
        planner: the registered planner that suits the task best (a name; the planners'
            registry is not imported here).
        overwrite: replace a task of the same name instead of raising.

    Raises:
        ValueError: ``name`` is taken (pass ``overwrite=True``) or ``config`` is no dataclass.
    """
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ValueError(f"register_task({name!r}): config must be a dataclass instance")
    if env is None:
        from tissuerl.envs.tissue_env import TissueEnv

        env = TissueEnv
    entry = TaskEntry(name, env, config, description, dict(env_kwargs or {}), demo_task, planner)
    return _TASKS.add(name, entry, overwrite=overwrite)


def list_tasks() -> list[str]:
    """Names of the registered tasks, sorted."""
    return _TASKS.names()


def task_entry(name: str) -> TaskEntry:
    """The registered task ``name``.

    Raises:
        UnknownTaskError: no such task (the message lists the registered ones).
    """
    return _TASKS.get(name)


def make(name: str = "paper", **overrides: Any) -> EnvBase:
    """A ready env for the registered task ``name``.

    Args:
        name: a name from :func:`list_tasks`.
        **overrides: configuration fields (e.g. ``workspace_half_px=40.0``) and env options
            (e.g. ``seed=0``, ``batch_size=[8]``, ``obs_source="vision"``).

    Raises:
        UnknownTaskError: no such task.
        TypeError: an override is neither a configuration field nor an env option.
    """
    entry = task_entry(name)
    fields = {f.name for f in dataclasses.fields(entry.config)}
    config_kw = {k: v for k, v in overrides.items() if k in fields}
    env_kw = {**entry.env_kwargs, **{k: v for k, v in overrides.items() if k not in fields}}
    params, takes_any = _keywords(entry.env)
    unknown = sorted(k for k in env_kw if k not in params and not takes_any)
    if unknown:
        options = sorted(fields | (params - {"config", "self"}))
        raise TypeError(f"make({name!r}): unknown overrides {unknown}; choose from {options}")
    return entry.env(entry.make_config(**config_kw), **env_kw)


def _keywords(factory: Callable) -> tuple[set[str], bool]:
    """The keyword names a factory takes, following ``**kwargs`` up a class's ``__init__``s;
    and whether it takes any keyword at all (a ``**kwargs`` that goes nowhere known)."""
    if not isinstance(factory, type):
        params = inspect.signature(factory).parameters.values()
        return {p.name for p in params}, any(p.kind is p.VAR_KEYWORD for p in params)
    names: set[str] = set()
    for cls in factory.__mro__:  # an env's metaclass hides __init__ from signature(cls)
        if "__init__" not in vars(cls):
            continue
        params = inspect.signature(vars(cls)["__init__"]).parameters.values()
        names |= {p.name for p in params if p.kind is not p.VAR_KEYWORD}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return names, False
        if cls.__module__.startswith("torchrl"):
            break
    return names, True


def _register_builtin() -> None:
    from tissuerl.envs.suite import register_builtin_tasks

    register_builtin_tasks()


_register_builtin()
