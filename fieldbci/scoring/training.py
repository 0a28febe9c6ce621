"""Training curves from checkpoint headers (the paper's Fig. 3 form): the normalized reward of
the periodic evaluations over environment steps, and the discriminator accuracy per
iteration where the algorithm has a discriminator (BCI, MAGAIL), one line per checkpoint."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fieldbci.errors import FieldbciError


@dataclass(frozen=True)
class TrainingCurve:
    label: str
    algo: str
    n_followers: int | None
    eval_steps: list[float]
    eval_reward: list[float]
    disc_steps: list[float]
    disc_accuracy: list[float]
    final_reward: float | None
    train_wall_s: float | None


def _series(rows: Any, x: str, y: str) -> tuple[list[float], list[float]]:
    xs: list[float] = []
    ys: list[float] = []
    for r in rows if isinstance(rows, list) else []:
        if isinstance(r, dict) and isinstance(r.get(x), int | float) and isinstance(r.get(y), int | float):
            xs.append(float(r[x]))
            ys.append(float(r[y]))
    return xs, ys


def read_curve(path: str | os.PathLike[str]) -> TrainingCurve:
    """The training figures a checkpoint's header holds (CheckpointError if unreadable;
    FieldbciError if it holds no training history)."""
    from fieldbci.learning.checkpoint import load_checkpoint

    header, _ = load_checkpoint(Path(path))
    figs = header.get("figures")
    if not isinstance(figs, dict) or not (figs.get("evals") or figs.get("history")):
        raise FieldbciError(f"checkpoint {path}: its header has no training history (figures.evals / figures.history)")
    es, er = _series(figs.get("evals"), "env_steps", "normalized_reward")
    if not es:  # an algorithm without periodic evaluations: its per-iteration reward
        es, er = _series(figs.get("history"), "env_steps", "normalized_reward")
    ds, da = _series(figs.get("history"), "env_steps", "disc_accuracy")
    final = figs.get("final_eval", {}).get("normalized_reward") if isinstance(figs.get("final_eval"), dict) else None
    n = header.get("n_followers")
    algo = str(header.get("algorithm", "?"))
    return TrainingCurve(
        label=f"{algo} ({Path(path).stem})", algo=algo, n_followers=None if n is None else int(n),
        eval_steps=es, eval_reward=er, disc_steps=ds, disc_accuracy=da,
        final_reward=None if final is None else float(final),
        train_wall_s=float(figs["train_wall_s"]) if isinstance(figs.get("train_wall_s"), int | float) else None,
    )


def plot_training(curves: Sequence[TrainingCurve], out_dir: Path, stem: str = "training") -> list[Path]:
    """training.png/.svg: reward over steps (left), discriminator accuracy (right, if any)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    has_disc = any(c.disc_steps for c in curves)
    fig, axes = plt.subplots(1, 2 if has_disc else 1, figsize=(11 if has_disc else 6, 4), squeeze=False)
    cmap = matplotlib.colormaps["tab10"]
    algos = sorted({c.algo for c in curves})
    sizes = sorted({c.n_followers or 0 for c in curves})
    styles = ["-", "--", ":", "-."]
    for c in curves:
        colour = cmap(algos.index(c.algo) % 10)
        ls = styles[sizes.index(c.n_followers or 0) % len(styles)]
        axes[0][0].plot(c.eval_steps, c.eval_reward, ls, marker="o", ms=3, color=colour, label=c.label)
        if has_disc and c.disc_steps:
            axes[0][1].plot(c.disc_steps, c.disc_accuracy, ls, marker="o", ms=3, color=colour, label=c.label)
    axes[0][0].set_xlabel("environment steps")
    axes[0][0].set_ylabel("normalized reward (evaluation)")
    axes[0][0].set_title("normalized reward over training", fontsize=10)
    axes[0][0].grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    if has_disc:
        axes[0][1].axhline(0.5, color="grey", lw=0.8, ls="--")
        axes[0][1].set_xlabel("environment steps")
        axes[0][1].set_ylabel("discriminator accuracy")
        axes[0][1].set_title("discriminator accuracy (0.5: cannot tell policy from expert)", fontsize=10)
        axes[0][1].grid(alpha=0.3)
        axes[0][1].legend(fontsize=7)
    fig.tight_layout()
    paths = []
    for ext in ("png", "svg"):
        p = out_dir / f"{stem}.{ext}"
        fig.savefig(p, dpi=120)
        paths.append(p)
    plt.close(fig)
    return paths
