"""The report's figures: matplotlib with the Agg backend, saved byte-identically.

Each function draws one figure from tables and arrays and returns the caption that says
what to see. PNGs are saved with ``metadata={"Software": None}`` and a fixed dpi, so a
rerun on the same inputs writes the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

__all__ = [
    "save",
    "fig_flag_ambiguity",
    "fig_tunnel_routes",
    "fig_tunnel_driven",
    "fig_learning_curve",
    "fig_dross",
    "fig_skim_scenes",
    "fig_bic",
    "fig_segmentation",
    "fig_skim_reproduction",
    "fig_raking_height",
    "fig_subtask_times",
    "fig_relevance",
    "fig_components",
    "fig_reactive_evaluation",
    "fig_reactive_paths",
    "fig_reactive_features",
    "fig_frameskill_paths",
    "fig_frameskill_errors",
]

ACTION_COLOURS = {
    "forward": "#4c72b0",
    "turn_left": "#55a868",
    "stop": "#8c8c8c",
    "u_turn": "#c44e52",
    "turn_right": "#dd8452",
    "T1": "#55a868",
    "T2": "#dd8452",
    "T3": "#c44e52",
}


#: the smallest font of any figure (small multiples included), points
SMALL = 8
#: one colour per task frame, the same in every panel and figure
FRAME_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#8172b2", "#937860", "#da8bc3")


def frame_colours(names: list[str]) -> dict[str, str]:
    """Return a colour per frame name, fixed by the sorted names (the same in every panel)."""
    return {n: FRAME_COLOURS[i % len(FRAME_COLOURS)] for i, n in enumerate(sorted(set(names)))}


def save(fig: Any, path: Path) -> None:
    """Write a PNG whose bytes depend only on the figure (no timestamps, no version)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def fig_flag_ambiguity(feats: pd.DataFrame, path: Path) -> str:
    """Paper Figs. 2-3: |distance vector| vs angular speed, without and with the flag."""
    d = np.linalg.norm(feats[["fd", "ld", "rd"]].to_numpy(), axis=1)
    asp = np.degrees(feats["asp"].to_numpy())
    truth = feats["truth"].to_numpy(dtype=object)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for a in ACTION_COLOURS:
        m = truth == a
        if m.any():
            ax[0].scatter(d[m], asp[m], s=9, color=ACTION_COLOURS[a], label=a)
            ax[1].scatter(
                d[m] + 6.0 * feats["flag"].to_numpy()[m], asp[m], s=9, color=ACTION_COLOURS[a]
            )
    ax[0].set(
        title="without IE: |[fd, ld, rd]|",
        xlabel="distance vector norm (m)",
        ylabel="angular speed (deg/s)",
    )
    ax[1].set(title="with IE: flag groups (|d| + 6 m x flag)", xlabel="|d| offset by flag (m)")
    ax[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    save(fig, path)
    return (
        "Distance-vector norm against the commanded angular speed at each 1 Hz decision, "
        "coloured by the demonstrated action. Left: the same state leads to left turns, "
        "right turns and U-turns. Right: split by the flag, each group holds one turning "
        "direction (the paper's Fig. 2 vs Fig. 3)."
    )


def fig_tunnel_routes(feats: pd.DataFrame, path: Path) -> str:
    """Paper Figs. 5-6: top view of the demonstrated routes, coloured by action."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for _, g in feats.groupby("episode_index"):
        ax.plot(g["odom_x"], g["odom_y"], color="0.8", lw=0.8, zorder=1)
    truth = feats["truth"].to_numpy(dtype=object)
    for a in ("forward", "turn_left", "stop", "u_turn", "turn_right"):
        m = truth == a
        ax.scatter(
            feats["odom_x"][m], feats["odom_y"][m], s=6, color=ACTION_COLOURS[a], label=a, zorder=2
        )
    ax.set(
        xlabel="x (m, odometry)",
        ylabel="y (m)",
        title="demonstrated routes (odometry)",
        aspect="equal",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    return (
        "Odometry of every demonstrated loop, one dot per decision coloured by action: out "
        "along the main drift, left at the junction, stop and U-turn before the muck pile, "
        "back, right at the junction, U-turn at the start. Odometry drifts with wheel slip."
    )


def _tunnel_outline(ax: Any, scene: dict[str, float]) -> None:
    L, B, W = scene["main_length_m"], scene["branch_length_m"], scene["width_m"]
    w2 = W / 2
    kw = {"color": "0.35", "lw": 1.0}
    ax.plot([0, 0], [-w2, w2], **kw)  # start wall
    ax.plot([0, L - w2], [w2, w2], **kw)
    ax.plot([L - w2, L - w2], [w2, B], **kw)
    ax.plot([L + w2, L + w2], [w2, B], **kw)
    ax.plot([L + w2, L + w2 + scene.get("stub_length_m", 3.0)], [w2, w2], **kw)
    ax.plot([0, L + w2 + scene.get("stub_length_m", 3.0)], [-w2, -w2], **kw)
    ax.add_patch(Rectangle((L - w2, B), W, 0.6, color="#7f6a55"))  # muck pile face


def fig_tunnel_driven(
    rollouts: pd.DataFrame, records: list[dict[str, Any]], stub_m: float, path: Path
) -> str:
    """Paper Fig. 6: the driven routes of every scene, with the no-flag ablation."""
    scenes = [r for r in records if r["mode"] == "autonomous" and "ablation" not in r]
    n = len(scenes)
    cols = min(4, max(1, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.0 * rows), squeeze=False)
    abl = {r["name"]: r for r in records if r.get("ablation") == "no_flag"}
    for ax, rec in zip(axes.ravel(), scenes, strict=False):
        name = rec["name"]
        _tunnel_outline(ax, rec["scene"] | {"stub_length_m": stub_m})
        if rec["kind"] == "training":
            g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "manual")]
            ax.plot(g["x"], g["y"], color="0.75", lw=0.8)
        g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "autonomous_no_flag")]
        if len(g):
            ax.plot(g["x"], g["y"], color="#c44e52", lw=0.8, ls="--", alpha=0.8)
        g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "autonomous")]
        for a, c in ACTION_COLOURS.items():
            m = (g["action"] == a).to_numpy()
            if m.any():
                ax.scatter(g["x"][m], g["y"][m], s=2, color=c, zorder=3)
        ok = "route completed" if rec["success"] else f"failed: {rec['failure']}"
        nf = abl.get(name)
        nf_txt = "" if nf is None else ("; no flag: ok" if nf["success"] else "; no flag: fails")
        ax.set_title(f"{name}\n{ok}{nf_txt}", fontsize=SMALL)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=SMALL)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[-1, 0].set_xlabel("x (m)", fontsize=SMALL)
    axes[-1, 0].set_ylabel("y (m)", fontsize=SMALL)
    handles = [
        Line2D([], [], color=c, marker="o", ls="", label=a)
        for a, c in ACTION_COLOURS.items() if not a.startswith("T")
    ] + [
        Line2D([], [], color="#c44e52", ls="--", label="no flag"),
        Line2D([], [], color="0.75", label="demonstration"),
    ]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=SMALL)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save(fig, path)
    nf_runs = [abl[r["name"]] for r in scenes if r["name"] in abl]
    done = sum(r["success"] for r in scenes)
    text = (
        f"Driven routes (top view, equal scale) of every scene: {done} of {n} completed by the "
        "learned policy, its path coloured by the action in force, the demonstrations grey "
        "(training scenes). Unseen tunnels have other lengths and widths."
    )
    if nf_runs:
        text += (
            f" The model fitted without the flag (dashed red) completes "
            f"{sum(r['success'] for r in nf_runs)} of {len(nf_runs)} (paper Fig. 1)."
        )
    return text


def fig_learning_curve(doc: dict[str, Any], path: Path) -> str:
    """Plot the supervisor loop: scenes completed, interventions and samples per round."""
    lc = doc["learning_curve"]
    r = np.array([e["round"] for e in lc])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.4))
    ax.bar(r - 0.2, [e["successes"] for e in lc], 0.4, color="#55a868", label="scenes completed")
    ax.bar(r + 0.2, [e["interventions"] for e in lc], 0.4, color="#c44e52", label="interventions")
    ax.axhline(lc[0]["scenes"], color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="round", ylabel="count", title="task success and interventions per round")
    ax.set_xticks(r)
    ax.legend(fontsize=SMALL)
    # the samples behind the model driven in each round: the initial batch, then each update
    used = [doc.get("initial_samples")] + [e.get("samples") for e in lc[:-1]]
    pts = [(e["round"], n, e["model"]) for e, n in zip(lc, used, strict=True) if n]
    if pts:
        bx.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color="#4c72b0")
        for a, n, m in pts:
            bx.annotate(m.split("@")[-1].join(("v", "")), (a, n), fontsize=SMALL, xytext=(4, -10),
                        textcoords="offset points")  # fmt: skip
    bx.set(xlabel="round", ylabel="training samples of the model driven",
           title="data and model versions")  # fmt: skip
    bx.set_xticks(r)
    fig.tight_layout()
    save(fig, path)
    return (
        "lfd improve: per round, the scenes the current model completes (green, of the dotted "
        "total) and the supervisor's interventions (red); right, the training samples of the "
        "model version driven in that round (each update adds the corrections). The loop "
        "starts from the initial batch only and stops when every scene is completed."
    )


def _dross_timeline(ax: Any, rec: dict[str, Any], per_ball: float, penalty: float) -> None:
    d = rec["dross"]
    tl = d["timeline"]
    eff = np.array(tl["in_bucket"]) * per_ball - np.array(tl["spilled"]) * penalty
    for op in d["operations"]:
        colour = ACTION_COLOURS["T2" if op["kind"] == "raking" else "T3"]
        ax.axvspan(op["start_s"], op["end_s"], color=colour, alpha=0.15, lw=0)
    ax.step(tl["t_s"], eff, where="post", color="k", lw=1.4, label="efficiency (%)")
    ax.step(tl["t_s"], tl["in_bucket"], where="post", color="#4c72b0", lw=0.9,
            label="balls in the bucket")  # fmt: skip
    ax.step(tl["t_s"], tl["spilled"], where="post", color="#c44e52", lw=0.9,
            label="balls spilled")  # fmt: skip
    ax.set(
        xlim=(0, d["budget_s"]),
        xlabel="time in the budget (s)",
        ylabel="efficiency (%), balls",
        title=f"{rec['name']} {rec['mode']}: {rec['efficiency_pct']:.0f} %, "
        f"{d['raking_operations']} raking and {d['scooping_operations']} scooping "
        "operations",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=SMALL, loc="upper left")


def fig_dross(records: list[dict[str, Any]], per_ball: float, penalty: float, path: Path) -> str:
    """Thesis Figs. 5.4-5.5: dross removed in the 100 s budget, every scene and one timeline."""
    runs = [r for r in records if r.get("dross", {}).get("timeline")]
    first = runs[0]["name"]
    shown = [r for r in runs if r["name"] == first]
    runs += [r["replay"] | {"name": r["name"], "mode": "replayed"} for r in runs if r.get("replay")]
    fig = plt.figure(figsize=(11, 2.8 + 2.4 * len(shown)))
    grid = fig.add_gridspec(len(shown), 2, width_ratios=(1.1, 1.0))
    bars = fig.add_subplot(grid[:, 0])
    names = sorted({r["name"] for r in runs})
    modes = [m for m in ("autonomous", "manual", "replayed") if any(r["mode"] == m for r in runs)]
    width = 0.8 / len(modes)
    colours = {"autonomous": "#c44e52", "manual": "0.35", "replayed": "0.75"}
    for i, mode in enumerate(modes):
        val = {r["name"]: r["efficiency_pct"] for r in runs if r["mode"] == mode}
        ys = [val.get(n, np.nan) for n in names]
        mean = float(np.nanmean(ys))
        bars.barh(np.arange(len(names)) + i * width, ys, width, color=colours[mode],
                  label=f"{mode} (mean {mean:.0f} %)")  # fmt: skip
    marks = ((68.0, "thesis autonomous 68 %", ":"), (90.0, "target manual 90 %", "--"),
             (100.0, "thesis manual 100 %", ":"))  # fmt: skip
    for x, label, ls in marks:
        bars.axvline(x, color="k", ls=ls, lw=1)
        bars.text(x, 0.3, label, transform=bars.get_xaxis_transform(), fontsize=SMALL,
                  ha="right", va="bottom", rotation=90)  # fmt: skip
    bars.axvline(0, color="k", lw=0.6)
    bars.set_yticks(np.arange(len(names)) + width * (len(modes) - 1) / 2, names, fontsize=SMALL)
    bars.invert_yaxis()
    bars.set(xlabel="dross removal efficiency in the budget (%)", title="every scene")
    bars.legend(fontsize=SMALL, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    for k, rec in enumerate(shown):
        _dross_timeline(fig.add_subplot(grid[k, 1]), rec, per_ball, penalty)
    fig.tight_layout()
    save(fig, path)
    return (
        f"Dross removal over the 100 s budget of repeated T1-T3 cycles (thesis Figs. "
        f"5.4-5.5), left in each of the {len(names)} scored scenes (the learned cycle "
        "repeated; where the scene has a demonstration, the simulated operator in closed "
        "loop - manual - and the demonstration repeated open loop; dotted the thesis' 68 % "
        "and 100 %, dashed the operator's 90 % target), right over time in "
        f"{first}: the efficiency ({per_ball:.3f} % per ball in the bucket, -{penalty:g} % "
        "per spilled ball, black), the balls in the bucket and spilled, with the raking (T2, "
        "orange) and scooping (T3, red) operations shaded."
    )


def fig_skim_scenes(
    rollouts: pd.DataFrame, records: list[dict[str, Any]], scene: Any, path: Path
) -> str:
    """Every scene's reproduction from above with its task frames (small multiples)."""
    auto = [r for r in records if r["mode"] == "autonomous"]
    cols = min(4, len(auto))
    rows = math.ceil(len(auto) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.9 * rows), squeeze=False)
    cx, cy = scene.bath_center
    sx, sy = scene.bath_size[0] / 2, scene.bath_size[1] / 2
    for ax, rec in zip(axes.ravel(), auto, strict=False):
        ax.add_patch(Rectangle((cx - sx, cy - sy), 2 * sx, 2 * sy, fill=False, color="0.5"))
        g = rollouts[(rollouts["scenario"] == rec["name"]) & (rollouts["mode"] == "autonomous")]
        for sub_task in ("T1", "T2", "T3"):
            m = (g["subtask"] == sub_task).to_numpy()
            ax.plot(g["exe_x"][m], g["exe_y"][m], color=ACTION_COLOURS[sub_task], lw=1.2)
        frames = list(rec.get("frames", {}).items())
        for k, (_, v) in enumerate(frames):
            ax.plot(v[0], v[1], "x^s"[k % 3], color="k", ms=6, mfc="none")
            ax.annotate(f"TP{k + 1}", (v[0], v[1]), fontsize=SMALL, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
        ax.set_title(f"{rec['name']}\n{_skim_outcome(rec, g, frames)}", fontsize=SMALL)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=SMALL)
    for ax in axes.ravel()[len(auto) :]:
        ax.axis("off")
    axes[-1, 0].set(xlabel="x (m)", ylabel="y (m)")
    handles = [Line2D([], [], color=ACTION_COLOURS[t], label=t) for t in ("T1", "T2", "T3")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=SMALL)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, path)
    done = sum(r["success"] for r in auto)
    return (
        f"Top view (equal scale) of every autonomous reproduction, {done} of {len(auto)} "
        "successful: training scenes (each demonstration's frames) and unseen ones (frames "
        "drawn from the scene's ranges), T1 green, T2 orange, T3 red, the task frames TP1, "
        "TP2, TP3 and the bath outline; each title gives how far the executed tool ended "
        "from the last frame (the bucket)."
    )


def _skim_outcome(rec: dict[str, Any], g: pd.DataFrame, frames: list[Any]) -> str:
    """Return a panel title's outcome: stopped, or how far the tool ended from the bucket."""
    if not rec["success"]:
        return "stopped"
    if not frames or g.empty:
        return "completed"
    end = g[["exe_x", "exe_y"]].to_numpy()[-1]
    gap = float(np.hypot(*(end - np.asarray(frames[-1][1][:2], dtype=float))))
    return f"ends {gap * 100:.0f} cm from TP{len(frames)}"


def fig_bic(model_json: dict[str, Any], path: Path) -> str:
    """BIC against the number of GMM components."""
    curve = model_json["metrics"]["bic_curve"]
    ks = sorted(int(k) for k in curve)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.plot(ks, [curve[str(k)] for k in ks], "o-")
    best = model_json["metrics"]["n_components"]
    ax.axvline(best, color="C3", ls="--", label=f"chosen K = {best}")
    ax.set(xlabel="components K", ylabel="BIC (lower is better)", title="tunnel GMM: BIC vs K")
    ax.legend()
    fig.tight_layout()
    save(fig, path)
    return f"BIC of the tunnel GMM for each K tried; the lowest (K = {best}) is kept."


def fig_segmentation(feats: pd.DataFrame, time_col: str, path: Path) -> str:
    """Segments found from the signals against the annotation, every demonstration."""
    groups = list(feats.groupby("episode_index"))
    episodes = len(groups)
    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.7 * episodes))
    labels: dict[str, int] = {}
    for row, (_, g) in enumerate(groups):
        t = g[time_col].to_numpy()
        for off, col in ((0.18, "segment"), (-0.18, "truth")):
            vals = g[col].to_numpy(dtype=object)
            start = 0
            for i in range(1, len(vals) + 1):
                if i == len(vals) or vals[i] != vals[start]:
                    colour = ACTION_COLOURS.get(str(vals[start]), "white")
                    labels.setdefault(str(vals[start]), 1)
                    ax.barh(
                        row + off, t[i - 1] - t[start], left=t[start], height=0.32, color=colour
                    )
                    start = i
    ax.set_yticks([r + d for r in range(episodes) for d in (-0.18, 0.18)])
    ax.set_yticklabels(
        [f"ep {e} {w}" for e, _ in groups for w in ("truth", "found")], fontsize=SMALL
    )
    ax.set(
        xlabel="time (s)", title="segmentation from the signals (found) vs the annotation (truth)"
    )
    handles = [
        Rectangle((0, 0), 1, 1, color=ACTION_COLOURS[k]) for k in labels if k in ACTION_COLOURS
    ]
    ax.legend(
        handles, [k for k in labels if k in ACTION_COLOURS], fontsize=SMALL, ncol=5,
        loc="lower center", bbox_to_anchor=(0.5, 1.06),
    )  # fmt: skip
    fig.tight_layout()
    save(fig, path)
    return (
        f"Every demonstration ({episodes}): the segments found from the signals above the "
        "annotated ones."
    )


def fig_skim_reproduction(
    demos: list[tuple[np.ndarray, np.ndarray]],
    repro: dict[str, tuple[np.ndarray, np.ndarray]],
    path: Path,
) -> str:
    """Thesis Fig. 5.1: demonstrations (thin) vs reproduction (bold) with the GMR envelope.

    ``demos``: (labels (n,), positions (n, 3)) per demonstration, all in the same scene's
    frame of reference; ``repro``: sub-task -> (mean (m, 3), std (m, 3)) at phase 0..1.
    """
    fig, ax = plt.subplots(3, 3, figsize=(11, 7), sharex=True)
    for c, s in enumerate(("T1", "T2", "T3")):
        for labels, pos in demos:
            seg = pos[labels == s]
            if len(seg) > 1:
                u = np.linspace(0, 1, len(seg))
                for r in range(3):
                    ax[r, c].plot(u, seg[:, r], color="0.6", lw=0.6)
        if s in repro:
            mean, std = repro[s]
            u = np.linspace(0, 1, len(mean))
            for r in range(3):
                ax[r, c].fill_between(
                    u,
                    mean[:, r] - 2 * std[:, r],
                    mean[:, r] + 2 * std[:, r],
                    color=ACTION_COLOURS[s],
                    alpha=0.25,
                )
                ax[r, c].plot(u, mean[:, r], color=ACTION_COLOURS[s], lw=2.2)
        ax[0, c].set_title(s)
        ax[2, c].set_xlabel("phase")
    for r, a in enumerate("xyz"):
        ax[r, 0].set_ylabel(f"{a} (m)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Tool position per axis and sub-task against phase: the demonstrations (thin grey) "
        "and the TP-GMR reproduction for the first training scene (bold) with +/- 2 GMR "
        "standard deviations; the demonstrations' frames differ, so their spread includes "
        "the frame jitter (thesis Fig. 5.1)."
    )


def fig_raking_height(rollouts: pd.DataFrame, zinc: float, path: Path) -> str:
    """Thesis Fig. 5.2: tool height against the zinc level during raking."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for mode, colour in (("manual", "0.5"), ("autonomous", "C3")):
        g = rollouts[(rollouts["mode"] == mode) & (rollouts["subtask"] == "T2")]
        for i, (_, s) in enumerate(g.groupby("scenario")):
            t = s["t_s"].to_numpy() - s["t_s"].to_numpy()[0]
            ax.plot(
                t, (s["exe_z"] - zinc) * 1000, color=colour, lw=0.7, label=mode if i == 0 else None
            )
    ax.axhline(0, color="k", lw=0.8)
    ax.set(
        xlabel="time in T2 (s)",
        ylabel="tool height - zinc level (mm)",
        title="bath disturbance while raking",
    )
    ax.legend()
    fig.tight_layout()
    save(fig, path)
    spread = {}
    for mode in ("manual", "autonomous"):
        g = rollouts[(rollouts["mode"] == mode) & (rollouts["subtask"] == "T2")]
        if len(g):
            spread[mode] = float(g.groupby("scenario")["exe_z"].std().mean()) * 1000
    text = (
        "Tool height relative to the zinc level during raking, every scene: replayed "
        "demonstrations (grey) and autonomous TP-GMR (red)."
    )
    if len(spread) == 2:
        text += (
            f" Height std per scene, mean: {spread['autonomous']:.2f} mm autonomous vs "
            f"{spread['manual']:.2f} mm manual (thesis Fig. 5.2: autonomous smoother)."
        )
    return text


def fig_subtask_times(summary: dict[str, Any], path: Path) -> str:
    """Thesis Fig. 5.3: time per sub-task, manual vs autonomous."""
    keys = [
        k
        for k in ("training_manual", "training_autonomous", "generalisation_autonomous")
        if k in summary
    ]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    width = 0.8 / max(1, len(keys))
    for i, k in enumerate(keys):
        vals = [summary[k]["time_s_mean"][s] for s in ("T1", "T2", "T3", "total")]
        ax.bar(np.arange(4) + i * width, vals, width, label=k.replace("_", " "))
    ax.set_xticks(np.arange(4) + width * (len(keys) - 1) / 2)
    ax.set_xticklabels(["T1", "T2", "T3", "total"])
    ax.set(ylabel="time (s)", title="time per sub-task (mean over scenes)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    return "Mean time per sub-task and per cycle (thesis Fig. 5.3: 43 s autonomous, 52 s manual)."


def fig_pace(pace: dict[str, Any], manual_s: float | None, path: Path) -> str:
    """Cycle time and tracking against the pace of the sweep, the thesis' times marked."""
    rows = pace["sweep"]
    x = np.array([r["pace"] for r in rows])
    t = np.array([r["time_s_mean"] for r in rows])
    ok = np.array([r["passed"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(x, t, color="0.5", lw=1)
    ax[0].scatter(x[ok], t[ok], color="tab:green", label="passed", zorder=3)
    ax[0].scatter(x[~ok], t[~ok], color="tab:red", marker="x", label="failed", zorder=3)
    ax[0].axhline(43.0, color="tab:blue", ls="--", lw=1, label="thesis autonomous 43 s")
    ax[0].axhline(52.0, color="tab:orange", ls="--", lw=1, label="thesis manual 52 s")
    if manual_s is not None:
        ax[0].axhline(manual_s, color="tab:orange", lw=1, label=f"replayed demos {manual_s:.1f} s")
    ax[0].axvline(pace["chosen"], color="k", lw=1, ls=":", label=f"chosen {pace['chosen']:g}x")
    ax[0].set(xlabel="pace (x the demonstrated)", ylabel="cycle time (s)", title="cycle time")
    ax[0].legend(fontsize=SMALL)
    ax[1].plot(x, [r["tracking_max_m"] * 1000 for r in rows], "o-", label="tracking max (mm)")
    ax[1].plot(
        x, [r["joint_speed_use_max"] * 100 for r in rows], "s-", label="joint speed use max (%)"
    )
    ax[1].plot(x, [r["balls_spilled"] for r in rows], "^-", label="balls spilled (all scenes)")
    ax[1].axhline(pace["tracking_max_m"] * 1000, color="tab:blue", ls="--", lw=1)
    ax[1].set(xlabel="pace (x the demonstrated)", title="training scenes, one cycle each")
    ax[1].legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    chosen = next(r for r in rows if r["pace"] == pace["chosen"])
    stop = pace.get("stopped_by")
    why = f"; {stop['pace']:g}x failed on {', '.join(stop['failed_on'])}" if stop else ""
    used = pace.get("scenes", {})
    n = used.get("swept", len(chosen["scenes"]))
    of_all = f" of {used['training']}" if n < used.get("training", 0) else ""
    full = max(len(r["scenes"]) for r in rows)
    cut = [r for r in rows if len(r["scenes"]) < full]  # stopped at its first failure
    part = "".join(
        f" {r['pace']:g}x stopped where it first failed ({len(r['scenes'])} of {full} runs: its "
        "points are over those)."
        for r in cut
    )
    return (
        f"The pace sweep over {n}{of_all} training scenes: "
        f"{pace['chosen']:g}x chosen "
        f"({chosen['time_s_mean']:.1f} s per cycle){why}.{part} Dashed: the thesis' 43 s and 52 s."
    )


def fig_relevance(arrays: dict[str, np.ndarray], meta: dict[str, Any], path: Path) -> str:
    """Frame relevance over phase per sub-task (thesis §4.2)."""
    grid = arrays["relevance_grid"]
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True)
    colours = frame_colours([f for s in meta["subtasks"].values() for f in s["frames"]])
    pinned = []
    for c, s in enumerate(("T1", "T2", "T3")):
        rel = arrays.get(f"{s}.relevance")
        if rel is None:
            continue
        names = list(meta["subtasks"][s]["frames"])
        for j, name in enumerate(names):
            ax[c].plot(grid, rel[:, j], label=name, color=colours[name])
        ax[c].set(title=s, xlabel="phase", ylim=(-0.02, 1.02))
        ax[c].legend(fontsize=SMALL)
        if len(names) > 1:
            pinned.append(
                f"{s} starts pinned to {names[int(np.argmax(rel[0]))]} and ends pinned to "
                f"{names[int(np.argmax(rel[-1]))]}"
            )
    ax[0].set_ylabel("relevance (normalised)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Which frame constrains the movement, along each sub-task: the normalised "
        "determinant of the GMR precision in each frame (one colour per frame in every "
        "panel)." + (f" {'; '.join(pinned)}." if pinned else "")
    )


def _ellipse(ax: Any, mean: np.ndarray, cov: np.ndarray, colour: str) -> None:
    """Draw the 2-sigma ellipse of a 2-D Gaussian."""
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(cov)
    angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
    w, h = 4.0 * np.sqrt(np.maximum(vals[::-1], 0.0))
    ax.add_patch(Ellipse(tuple(mean), w, h, angle=angle, fill=False, color=colour, lw=1.5))


def fig_components(
    panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[str, str]]], path: Path
) -> str:
    """Mixture components as 2-sigma ellipses over the data, one panel per view.

    ``panels``: (title, data (n, 2), means (K, 2), covariances (K, 2, 2), axis labels).
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.0), squeeze=False)
    for ax, (title, data, means, covs, (xl, yl)) in zip(axes[0], panels, strict=True):
        ax.scatter(data[:, 0], data[:, 1], s=2, color="0.7")
        for k in range(len(means)):
            _ellipse(ax, means[k], covs[k], f"C{k % 10}")
        ax.set(title=title, xlabel=xl, ylabel=yl)
    fig.tight_layout()
    save(fig, path)
    return (
        "Mixture components (2-sigma ellipses of their marginals) over the training data: "
        "for skim, the raking (T2) TP-GMM seen from TP1 and from TP2 - tight where a frame "
        "pins the motion; for tunnel, the GMM in the (fd, asp) plane."
    )


def finite(x: float) -> str:
    """Format a number for the report (NaN as a dash)."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:g}"


def _action_colours(actions: list[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {a: ACTION_COLOURS.get(a, cmap(i % 10)) for i, a in enumerate(actions)}


def fig_reactive_evaluation(evaluation: dict[str, Any], actions: list[str], path: Path) -> str:
    """Leave-one-episode-out: accuracy of the policy and the baselines, and its confusion."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [1, 1.3]})
    names = [("policy", "GMM policy"), ("knn", "k-NN"), ("random_forest", "RandomForest")]
    acc = [evaluation[m]["accuracy"] for m, _ in names]
    bars = ax0.bar([n for _, n in names], acc, color=["#4c72b0", "#8c8c8c", "#8c8c8c"])
    for b, v in zip(bars, acc, strict=True):
        ax0.text(b.get_x() + b.get_width() / 2, v + 0.01, f"{v:.3f}", ha="center", fontsize=8)
    ax0.set(ylim=(0, 1.08), ylabel="accuracy (held-out episodes)",
            title=f"leave-one-episode-out, {evaluation['folds']} folds")  # fmt: skip
    conf = np.asarray(evaluation["policy"]["confusion"], dtype=np.float64)
    share = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1)
    ax1.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(actions)):
        for j in range(len(actions)):
            ax1.text(j, i, str(int(conf[i, j])), ha="center", va="center", fontsize=SMALL,
                     color="white" if share[i, j] > 0.5 else "black")  # fmt: skip
    ax1.set_xticks(range(len(actions)), actions, rotation=30, ha="right", fontsize=SMALL)
    ax1.set_yticks(range(len(actions)), actions, fontsize=SMALL)
    ax1.set(xlabel="predicted", ylabel="demonstrated", title="policy confusion (counts)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Left: accuracy on held-out episodes of the fitted policy and of two scikit-learn "
        "baselines on the same features and folds. Right: the policy's confusion matrix."
    )


def fig_reactive_paths(
    segments: np.ndarray,
    waypoints: list[tuple[float, float, float]],
    rollouts: pd.DataFrame,
    runs: list[dict[str, Any]],
    path: Path,
) -> str:
    """Draw the scene's walls, its waypoints and every closed-loop run from its start pose."""
    fig, ax = plt.subplots(figsize=(7, 5.5))
    for x0, y0, x1, y1 in segments:
        ax.plot([x0, x1], [y0, y1], color="black", lw=1.5)
    for x, y, r in waypoints:
        ax.add_patch(Circle((x, y), r, fill=False, ls=":", color="#8c8c8c"))
    ok = {r["name"]: r["success"] for r in runs if r["mode"] == "autonomous"}
    for (name, mode), g in rollouts.groupby(["scenario", "mode"], sort=True):
        if mode != "autonomous":
            ax.plot(g["x"], g["y"], color="#bbbbbb", lw=0.6, zorder=0)
            continue
        colour = "#4c72b0" if ok.get(str(name)) else "#c44e52"
        ax.plot(g["x"], g["y"], color=colour, lw=0.8, alpha=0.8)
        ax.plot(g["x"].iloc[0], g["y"].iloc[0], "o", color=colour, ms=3)
    n_ok = sum(ok.values())
    title = f"closed loop: {n_ok} of {len(ok)} runs complete"
    ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)", title=title)
    handles = [
        Line2D([], [], color="#4c72b0", label="completed"),
        Line2D([], [], color="#c44e52", label="failed"),
        Line2D([], [], color="#bbbbbb", label="demonstration"),
        Line2D([], [], color="#8c8c8c", ls=":", label="waypoint"),
    ]
    ax.legend(handles=handles, fontsize=SMALL, loc="best")
    fig.tight_layout()
    save(fig, path)
    return (
        "The fitted policy driving the scene from every start pose (dots), with the same "
        "online feature code as lfd extract; grey: the demonstrations' logged paths; "
        "dotted circles are the route's waypoints."
    )


def fig_reactive_features(
    feats: pd.DataFrame, inputs: list[str], actions: list[str], path: Path
) -> str:
    """Scatter two feature columns of every decision, coloured by the demonstrated action."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    colours = _action_colours(actions)
    a, b = inputs[0], inputs[1] if len(inputs) > 1 else inputs[0]
    for act in actions:
        g = feats[feats["segment"] == act]
        if len(g):
            ax.scatter(g[a], g[b], s=4, color=colours[act], label=f"{act} ({len(g)})", alpha=0.6)
    ax.set(xlabel=f"{a} (m)", ylabel=f"{b} (m)", title="decisions by demonstrated action")
    ax.legend(fontsize=SMALL, markerscale=3)
    fig.tight_layout()
    save(fig, path)
    return f"Every decision's {a} and {b}, coloured by the action the operator demonstrated."


def fig_frameskill_paths(rollouts: pd.DataFrame, runs: list[dict[str, Any]], path: Path) -> str:
    """Top view of the first unseen placements: TP-GMM and world-frame tool paths."""
    names = sorted({r["name"] for r in runs if r["mode"] == "autonomous"})[:4]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(2.6 * max(1, len(names)), 4.6))
    axes = np.atleast_1d(axes)
    lim_x = (float(rollouts["x"].min()) - 0.05, float(rollouts["x"].max()) + 0.05)
    lim_y = (float(rollouts["y"].min()) - 0.05, float(rollouts["y"].max()) + 0.05)
    for ax, name in zip(axes, names, strict=False):
        ax.set(xlim=lim_x, ylim=lim_y)
        g = rollouts[rollouts["scenario"] == name]
        for abl, colour, label in (
            (None, "#4c72b0", "TP-GMM"),
            ("world_frame", "#c44e52", "world GMR"),
        ):
            h = g[g["ablation"].isna()] if abl is None else g[g["ablation"] == abl]
            ax.plot(h["x"], h["y"], color=colour, lw=1.0, label=label)
        rec = next(r for r in runs if r["name"] == name and "ablation" not in r)
        for fname, pose in rec["frames"].items():
            ax.plot(pose[0], pose[1], "k+", ms=9)
            ax.annotate(
                fname, (pose[0], pose[1]), fontsize=SMALL, xytext=(3, 3),
                textcoords="offset points",
            )  # fmt: skip
        ax.set(aspect="equal", adjustable="box", title=name, xlabel="x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    return (
        "Tool paths seen from above for unseen placements of the task frames (+): TP-GMM "
        "follows the frames, the world-frame GMR goes where the frames were on average."
    )


def fig_frameskill_errors(summary: dict[str, Any], tolerance: float, path: Path) -> str:
    """Mean end error of every sub-task: TP-GMM, world-frame GMR, the demonstrations."""
    groups = [
        ("generalisation_autonomous", "TP-GMM (unseen)", "#4c72b0"),
        ("generalisation_autonomous_world_frame", "world GMR (unseen)", "#c44e52"),
        ("training_manual", "demonstrations", "#8c8c8c"),
    ]
    present = [(k, lab, c) for k, lab, c in groups if k in summary]
    subs = list(summary[present[0][0]]["end_error_m_mean"]) if present else []
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    width = 0.8 / max(1, len(present))
    for i, (k, lab, c) in enumerate(present):
        vals = [summary[k]["end_error_m_mean"][s] * 1000 for s in subs]
        ax.bar(np.arange(len(subs)) + i * width, vals, width, color=c, label=lab)
    ax.axhline(
        tolerance * 1000, color="black", ls=":", lw=1, label=f"tolerance {tolerance * 1000:g} mm"
    )
    ax.set_xticks(np.arange(len(subs)) + width * (len(present) - 1) / 2, subs)
    ax.set(ylabel="distance to target at the end (mm)", yscale="log", title="sub-task end errors")
    ax.legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    return "Mean distance of each sub-task's end to its target frame (log scale), per model."
