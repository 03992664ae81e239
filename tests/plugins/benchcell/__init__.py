"""A frame-skill cell from a user's package: the family's table, with a bench to keep off.

A work cell whose scene is the family's tabletop plus one fixed obstacle - a bench
``bench_height_m`` high at ``bench_center_m`` - and whose report adds a row counting
the runs a collision stopped. Registered as ``bench`` through the ``lfdpipe.cells``
entry point by ``tests/tasks/test_cells.py``; a config picks it with
``[scene] kind = "bench"``, everything else is the frame-skill family's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from lfdpipe.config import Config
from lfdpipe.tasks import HeadlineRow, ReproduceContext
from lfdpipe.tasks.frameskill.config import FrameSkillConfig, FrameSkillScene, SceneBox
from lfdpipe.tasks.frameskill.task import TabletopCell


@dataclass(frozen=True)
class BenchScene(FrameSkillScene):
    """``[scene]`` of the bench cell: the family's keys, and the bench."""

    kind: str = field(default="bench", metadata={"choices": ("bench",)})
    bench_height_m: float = field(default=0.05, metadata={"gt": 0.0, "le": 0.5})
    bench_center_m: tuple[float, float] = (0.0, 0.6)


@dataclass(frozen=True)
class BenchConfig(FrameSkillConfig):
    """A frame-skill config in the bench cell."""

    scene: BenchScene


class BenchCell(TabletopCell):
    """The tabletop with a bench: one more box, watched by the family's monitor."""

    name = "bench"
    description = "the family's table with a bench beside the arm"
    config_class = BenchConfig

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reproduce on the family's table with the bench added as a box."""
        c = self.config(cfg)
        h, (x, y) = c.scene.bench_height_m, c.scene.bench_center_m
        bench = SceneBox(center_m=(x, y, h / 2), size_m=(0.3, 0.05, h))
        scene = replace(c.scene, boxes={**c.scene.boxes, "bench": bench})
        return super().reproduce(replace(c, scene=scene), ctx)

    def headline(self, cfg: Config, metrics: dict[str, Any]) -> list[HeadlineRow]:
        """The family's rows and the bench's: how many runs a collision stopped."""
        runs = [r for r in metrics["reproduce"]["scenarios"] if r["mode"] == "autonomous"]
        stopped = sum(1 for r in runs if r["collisions"])
        row = ("runs a collision stopped (the bench cell)", f"{stopped} of {len(runs)}", "-", "")
        return [*super().headline(cfg, metrics), row]


#: The entry point's target.
BENCH = BenchCell()
