"""Take a fitted model to the robot: load it as the policy that drives.

>>> from lfdpipe.policy import load_policy
>>> policy = load_policy("corridor-policy@3", "configs/corridor.toml")  # doctest: +SKIP
>>> policy.reset()  # doctest: +SKIP
>>> decision = policy.act(RangeScan(t_s, ranges))  # doctest: +SKIP

The policy is the family's runtime - the same object ``lfd reproduce``'s closed loop
drives with - so what the reproduction measured is what the robot runs. Its
observation and decision are the family's:

- reactive (:class:`~lfdpipe.tasks.reactive.runtime.ReactivePolicy`): a
  :class:`RangeScan` (the scan's time, its ranges in the config's beam order, odometry
  where the driver turns by angle) in, a :class:`ReactiveDecision` (the action, the
  commanded linear and angular speed, P(action), the monitor's Mahalanobis distance and
  deviation warning) out;
- frame-skill (:class:`~lfdpipe.tasks.frameskill.runtime.FrameSkillPolicy`): a
  :class:`ToolObservation` (its time, the tool's position, the task frames' poses with
  the first of a run) in, a :class:`ToolDecision` (the next control tick's target pose,
  its GMR covariance and sub-task, the monitor's Mahalanobis distance and warning) out.

A model is loaded only when its digests verify (``lfd models verify``); a bad
observation raises :class:`~lfdpipe.errors.ObservationError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Never

from lfdpipe.errors import ArtefactError
from lfdpipe.io.artefacts import load_model, parse_ref
from lfdpipe.sections import Config
from lfdpipe.tasks import get_task, load_config
from lfdpipe.tasks.base import Policy
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy, ToolDecision, ToolObservation
from lfdpipe.tasks.reactive.runtime import Odometry, RangeScan, ReactiveDecision, ReactivePolicy

__all__ = [
    "load_policy", "model_location", "Policy", "ReactivePolicy", "RangeScan", "Odometry",
    "ReactiveDecision", "FrameSkillPolicy", "ToolObservation", "ToolDecision",
]  # fmt: skip


def model_location(model: str | Path, cfg: Config) -> tuple[Path, str, int | None]:
    """Return (models folder, name, version) of ``model``.

    ``model`` is ``NAME``, ``NAME@VERSION`` (in the config's ``<run_dir>/models``), a
    model's folder (``.../models/NAME``: its newest version) or a version's folder
    (``.../models/NAME/v0003``).
    """
    path = Path(model)
    if (path / "model.json").is_file():
        digits = path.name.lstrip("v")
        if not digits.isdigit():
            raise ArtefactError(f"{path}: a model version's folder is named like v0003")
        return path.parent.parent, path.parent.name, int(digits)
    if path.is_dir():
        return path.parent, path.name, None
    name, version = parse_ref(str(model))
    return cfg.run_dir / "models", name, version


def load_policy(model: str | Path, config: Config | str | Path) -> Policy[Never, object]:
    """Load a verified model as its family's policy.

    Parameters
    ----------
    model : str or Path
        ``NAME``, ``NAME@VERSION`` or a model's or version's folder
        (:func:`model_location`).
    config : Config, str or Path
        The task config the model drives with (its sensor, its features, its driver),
        loaded or a path to it.

    Raises
    ------
    ArtefactError
        No such model or version, a digest that does not verify, a model of another
        family than the config's.
    ConfigError
        A config that does not load.
    """
    cfg = config if isinstance(config, Config) else load_config(config)
    models, name, version = model_location(model, cfg)
    arrays, meta = load_model(models, name, version)
    return get_task(cfg.task).policy(cfg, arrays, meta)
