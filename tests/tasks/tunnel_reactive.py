"""The tunnel seed's config (``configs/tunnel.toml``) as the tests drive it: smaller, elsewhere.

:func:`tunnel_as_reactive` writes the shipped config with its run folder and synth
output in a test's temporary folder, reading other logs, and with fewer scenes or
comparisons where a test needs fewer; every other value is the shipped one.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from tests.conftest import CONFIGS

__all__ = ["tunnel_as_reactive", "DEMONSTRATED_ROUTE", "PAPER_CLAIMS", "toml_text"]

_SHIPPED = tomllib.loads((CONFIGS / "tunnel.toml").read_text())

#: the route every demonstration drives, action by action
DEMONSTRATED_ROUTE: list[str] = list(_SHIPPED["reproduce"]["route"])
#: the seed paper's claims beside the family's headline rows (000_*.txt)
PAPER_CLAIMS: dict[str, str] = dict(_SHIPPED["report"]["claims"])


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def toml_text(doc: dict[str, Any]) -> str:
    """``doc`` as TOML: plain keys first, then one table per section, nested ones dotted.

    A dict of scalars inside a section of scalars (``layout_params``) is an inline table;
    one whose values are dicts, or a section's own sub-table, is a table of its own.
    """
    lines: list[str] = []

    def table(name: str, d: dict[str, Any]) -> None:
        subs = {k: v for k, v in d.items() if isinstance(v, dict) and _is_table(name, k, v)}
        plain = {k: v for k, v in d.items() if k not in subs}
        if name:
            lines.append(f"[{name}]")
        lines.extend(f"{_key(k)} = {_value(v)}" for k, v in plain.items())
        for k, v in subs.items():
            table(f"{name}.{k}" if name else k, v)

    table("", doc)
    return "\n".join(lines) + "\n"


def _is_table(parent: str, key: str, v: dict[str, Any]) -> bool:
    """Whether ``parent.key`` is written as a table (else inline: ``layout_params``)."""
    return not (parent == "scene" and key == "layout_params")


def tunnel_as_reactive(
    tmp: Path,
    data: Path,
    *,
    simulator: str = "pybullet",
    starts: int = 10,
    unseen: int = 0,
    flag: str = "route",
    no_flag: bool = False,
    variants: tuple[str, ...] = (),
    comparison_scenes: int = 0,
    improve_input: Path | None = None,
    improve_unseen: int = 0,
    sweep: dict[str, list[float]] | None = None,
    sweep_scenes: int = 0,
) -> Path:
    """Write configs/tunnel.toml reading ``data``, these scenes and comparisons; return its path.

    ``starts``: the first this many training starts; ``unseen``, ``no_flag``,
    ``variants``, ``comparison_scenes``: those keys of ``[reproduce]``;
    ``improve_input`` (default: the shipped weak start the loop records) and
    ``improve_unseen``: the supervisor loop's start and unseen worlds; ``sweep``,
    ``sweep_scenes``: the band sweep. No full-evaluation profile.
    """
    doc = json.loads(json.dumps(_SHIPPED))  # a deep copy
    doc["run_dir"] = str(tmp / "run")
    doc["synth"]["out"] = str(tmp / "synth")
    doc["ingest"]["input"] = str(data)
    doc["scene"]["starts"] = doc["scene"]["starts"][:starts]
    doc["scene"]["simulator"] = simulator
    doc["extract"]["flag"] = flag
    rep = doc["reproduce"]
    rep |= {"unseen_scenes": unseen, "no_flag": no_flag, "variants": list(variants)}
    rep["comparison_scenes"] = comparison_scenes
    if sweep:
        rep |= {"sweep_scenes": sweep_scenes, "sweep": sweep}
    if improve_input is not None:  # the loop starts from these logs, not its recorded weak start
        doc["improve"] |= {"initial_input": str(improve_input), "weak_start_demos": 0}
    doc["improve"]["unseen_scenes"] = improve_unseen
    del doc["evaluate"]
    cfg = tmp / "tunnel-reactive.toml"
    cfg.write_text(toml_text(doc))
    return cfg
