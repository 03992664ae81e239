"""The run configuration: a task's config class loaded from ``configs/*.toml``.

The ``task`` key picks the task (:mod:`lfdpipe.tasks`); its ``config_class`` says which
sections the file may hold (:mod:`lfdpipe.sections` and the task's own). The loader
(:mod:`lfdpipe._configload`) refuses unknown keys, wrong types and out-of-range values
with a :class:`~lfdpipe.errors.ConfigError` naming the key and the file; an unknown
``task`` is refused listing the registered ones. Paths are relative to the config file.
``--set section.key=value`` overrides any key before the dataclasses are built, so
overrides are validated like the file itself.

Evaluation profiles: a table ``[evaluate.NAME]`` holds config tables of its own
(``[evaluate.full.reproduce]``, ...) that ``--evaluate NAME`` lays over the file's
before the ``--set`` overrides: the file's values are the everyday evaluation (``make
pipeline``), a profile the exhaustive one (``make evaluate``: every variant on every
scene). Every profile is validated whenever the file is loaded, its errors named
``[evaluate.NAME]``.
"""

from __future__ import annotations

import copy
import difflib
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, get_type_hints

from lfdpipe._configload import (
    apply_override,
    blame_for,
    build,
    overrides_in_force,
    parse_override,
)
from lfdpipe.errors import ConfigError
from lfdpipe.sections import (
    NONNEG,
    POS,
    PROB,
    Config,
    CsvColumns,
    ExtractBase,
    FitBase,
    ImproveBase,
    IngestConfig,
    KeyCheck,
    Section,
    SegmentBase,
    SynthConfig,
    section_names,
)

__all__ = [
    "Config",
    "Section",
    "SynthConfig",
    "CsvColumns",
    "IngestConfig",
    "ExtractBase",
    "SegmentBase",
    "FitBase",
    "ImproveBase",
    "load_config",
    "section_names",
    "POS",
    "NONNEG",
    "PROB",
]


def _read_toml(path: Path) -> dict[str, Any]:
    where = str(path)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read config ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc})") from None
    return data


#: How the loader finds a config's class: the ``task`` key's value -> the task's class
#: (:func:`lfdpipe.tasks.load_config` passes the task registry's), given the file's tables:
#: a family may build a config as the class one of its keys names (``[scene] kind``).
ClassOf = Callable[[str, Mapping[str, Any]], type[Config]]


def load_config(
    path: Path | str,
    overrides: list[str] | tuple[str, ...] = (),
    evaluate: str | None = None,
    *,
    config_class: ClassOf,
) -> Config:
    """Load and validate a config file as the class ``config_class`` names for its task.

    Parameters
    ----------
    path : Path or str
        The TOML file.
    overrides : list of str
        ``section.key=value`` strings applied before validation.
    evaluate : str, optional
        The evaluation profile ``[evaluate.NAME]`` laid over the file first.
    config_class : callable
        The config class of a task name and the file's tables (raising ConfigError for
        an unknown task, KeyCheck for a key that names an unknown class).

    Returns
    -------
    Config
        The frozen, validated configuration: an instance of the task's
        ``config_class``.

    Raises
    ------
    ConfigError
        When the file is missing, is not TOML, the task is not registered, any key
        is unknown or invalid (in the file or any evaluation profile), or ``evaluate``
        names no profile of the file.
    """
    path = Path(path)
    where = str(path)
    data = _read_toml(path)
    profiles = _profiles(data, where)
    if evaluate is not None:
        if evaluate not in profiles:
            has = ", ".join(sorted(profiles)) or "none"
            raise ConfigError(
                f"{where}: --evaluate {evaluate}: no [evaluate.{evaluate}] table "
                f"(the config's profiles: {has})"
            )
        _lay_over(data, profiles[evaluate])
    for name, table in profiles.items():
        if name != evaluate:  # the one in force is validated by the build below
            _check_profile(path, copy.deepcopy(data), name, table, config_class)
    return _build_config(path, data, overrides, config_class)


def _check_run_dir_apart(where: str, run_dir: Path, sections: dict[str, Any]) -> None:
    """Refuse a run folder that is, or lies inside, a folder of logs the config reads.

    ``lfd ingest`` searches its input recursively: a run inside it would ingest its own
    outputs (``repro.mcap``, the supervisor's correction logs) on the next run.
    """
    logs = [
        ("ingest.input", getattr(sections.get("ingest"), "input", None)),
        ("improve.initial_input", getattr(sections.get("improve"), "initial_input", None)),
        ("synth.out", getattr(sections.get("synth"), "out", None)),
    ]
    for key, folder in logs:
        if not isinstance(folder, Path) or not folder.is_absolute():
            continue  # a class default, not a folder the file names
        folder = folder.resolve()
        if run_dir == folder or folder in run_dir.parents:
            raise ConfigError(
                f"{where}: key 'run_dir' is {run_dir}: inside {key} {folder}; the run's "
                "outputs would be read as logs (give the run a folder of its own)"
            )


def _profiles(data: dict[str, Any], where: str) -> dict[str, dict[str, Any]]:
    """Take the ``[evaluate.NAME]`` tables out of ``data``; refuse a malformed one."""
    raw = data.pop("evaluate", {})
    if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
        raise ConfigError(
            f"{where}: key 'evaluate' expected tables [evaluate.NAME] of config sections, "
            f"got {raw!r}"
        )
    for name, table in raw.items():
        fixed = sorted({"task", "run_dir", "evaluate"} & set(table))
        if fixed:
            raise ConfigError(
                f"{where}: [evaluate.{name}]: key '{fixed[0]}' cannot change with the "
                "evaluation (a profile holds config sections)"
            )
    return raw


def _lay_over(base: dict[str, Any], top: dict[str, Any]) -> None:
    """Merge the tables of ``top`` into ``base``, key by key (values replace)."""
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _lay_over(base[key], value)
        else:
            base[key] = copy.deepcopy(value)


def _check_profile(
    path: Path, data: dict[str, Any], name: str, table: dict[str, Any], config_class: ClassOf
) -> None:
    """Raise a ConfigError naming ``[evaluate.NAME]`` when the profile does not load."""
    _lay_over(data, table)
    try:
        _build_config(path, data, (), config_class)
    except ConfigError as exc:
        msg = str(exc).removeprefix(f"{path}: ")
        raise ConfigError(f"{path}: [evaluate.{name}]: {msg}") from None


def _build_config(
    path: Path, data: dict[str, Any], overrides: list[str] | tuple[str, ...], config_class: ClassOf
) -> Config:
    """Apply ``overrides`` to the file's ``data`` and build the task's config class."""
    where = str(path)
    for text in overrides:
        key_path, value = parse_override(text)
        apply_override(data, key_path, value)
    task_name = data.get("task")
    if not isinstance(task_name, str):
        raise ConfigError(f"{where}: key 'task' expected the name of a task, got {task_name!r}")
    try:
        cls = config_class(task_name, data)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except KeyCheck as exc:
        with overrides_in_force(overrides):
            blame = blame_for(exc.key, where)
        raise ConfigError(f"{blame}: key '{exc.key}': {exc}") from None
    names = section_names(cls)
    allowed = {"task", "run_dir", *names}
    unknown = sorted(set(data) - allowed)
    if unknown:
        near = difflib.get_close_matches(unknown[0], sorted(allowed), n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        with overrides_in_force(overrides):
            blame = blame_for(unknown[0], where)
        raise ConfigError(
            f"{blame}: unknown key {', '.join(repr(k) for k in unknown)}{hint}; "
            f"known: {', '.join(sorted(allowed))}"
        )
    base = path.resolve().parent
    run_dir_raw = data.get("run_dir", f"../runs/{task_name}")
    if not isinstance(run_dir_raw, str):
        raise ConfigError(f"{where}: key 'run_dir' expected str, got {run_dir_raw!r}")
    hints = get_type_hints(cls)
    sections: dict[str, Any] = {}
    with overrides_in_force(overrides):
        for name in names:
            table = data.get(name, {})
            if not isinstance(table, dict):
                raise ConfigError(f"{where}: key '{name}' expected a table, got {table!r}")
            sections[name] = build(hints[name], table, where, base, prefix=name)
    with overrides_in_force(overrides):
        blame = blame_for("run_dir", where)
    if not run_dir_raw.strip():
        raise ConfigError(
            f"{blame}: key 'run_dir' is empty: name the run's own folder (default "
            f"../runs/{task_name})"
        )
    run_dir = (base / run_dir_raw).resolve()
    if run_dir == Path(run_dir.anchor) or run_dir == Path.home():
        raise ConfigError(
            f"{where}: key 'run_dir' is {run_dir}: a run folder of its own, not the "
            "filesystem root or the home folder"
        )
    _check_run_dir_apart(blame, run_dir, sections)
    cfg = cls(task=task_name, run_dir=run_dir, source=path.resolve(), **sections)
    try:
        cfg.check()
    except KeyCheck as exc:
        with overrides_in_force(overrides):
            given = [b for k in (exc.key, *exc.others) if (b := blame_for(k, where)) != where]
        blame = given[0] if given else where
        raise ConfigError(f"{blame}: key '{exc.key}': {exc}") from None
    return cfg
