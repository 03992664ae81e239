"""The task registry: the one place that knows which tasks exist.

Built-in tasks are listed here by import path and loaded on first use; a user's package
adds its own through the ``lfdpipe.tasks`` entry-point group, without forking::

    [project.entry-points."lfdpipe.tasks"]
    conveyor = "mypkg.conveyor:ConveyorTask"

An entry point names a :class:`~lfdpipe.tasks.base.Task` subclass; its ``name`` must be
the entry point's name.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lfdpipe import config as _config
from lfdpipe.errors import ConfigError
from lfdpipe.plugins import load_target, registered
from lfdpipe.tasks.base import Task

__all__ = ["get_task", "load_config", "registered_tasks", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "lfdpipe.tasks"

_BUILTIN = {
    "reactive": "lfdpipe.tasks.reactive.task:ReactiveTask",
    "frameskill": "lfdpipe.tasks.frameskill.task:FrameSkillTask",
}


def registered_tasks() -> dict[str, str]:
    """Return every registered task name and the ``module:Class`` it loads from.

    Built-in tasks come first; an entry point may not shadow a built-in name.
    """
    return registered(_BUILTIN, ENTRY_POINT_GROUP)


def _load(name: str, target: str) -> Task[Any]:
    try:
        cls = load_target(target)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"task {name!r}: cannot load {target} ({exc})") from None
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise ConfigError(f"task {name!r}: {target} is not a lfdpipe.tasks.Task subclass")
    if cls.name != name:
        raise ConfigError(f"task {name!r}: {target} calls itself {cls.name!r}")
    return cls()


@functools.cache
def get_task(name: str) -> Task[Any]:
    """Return the task registered as ``name``.

    Raises
    ------
    ConfigError
        When no task of that name is registered (listing the registered ones), or its
        plugin cannot be loaded.
    """
    tasks = registered_tasks()
    if name not in tasks:
        raise ConfigError(
            f"key 'task' must be one of the registered tasks {', '.join(tasks)}, got {name!r}"
        )
    return _load(name, tasks[name])


def _config_class(name: str, data: Mapping[str, Any]) -> type[_config.Config]:
    return get_task(name).config_class_for(data)


def load_config(
    path: Path | str, overrides: list[str] | tuple[str, ...] = (), evaluate: str | None = None
) -> _config.Config:
    """Load and validate a config file as its task's config class.

    :func:`lfdpipe.config.load_config` with the registry's classes: ``overrides`` are
    ``section.key=value`` strings applied before validation, ``evaluate`` names the
    ``[evaluate.NAME]`` profile laid over the file first.

    Raises
    ------
    ConfigError
        When the file is missing, is not TOML, the task is not registered, any key is
        unknown or invalid, or ``evaluate`` names no profile of the file.
    """
    return _config.load_config(path, overrides, evaluate, config_class=_config_class)
