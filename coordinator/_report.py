"""What a finished run leaves in its directory: summary.json, best_program.txt, the curve."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["write_fitness_curve", "write_run_outputs"]


def write_run_outputs(run_dir: Path, summary: dict[str, Any],
                      history: Sequence[Sequence[float]], population: int,
                      curve: bool = True) -> None:
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (run_dir / "best_program.txt").write_text(summary["best_program"] + "\n")
    rows = ["evaluations,generations,best_fitness"]
    rows += [f"{int(e)},{e / population:.4f},{f:.4f}" for e, f in history]
    (run_dir / "fitness_curve.csv").write_text("\n".join(rows) + "\n")
    if curve:
        write_fitness_curve(run_dir / "fitness_curve.png", history, population, summary)


def write_fitness_curve(path: Path, history: Sequence[Sequence[float]], population: int,
                        summary: dict[str, Any]) -> None:
    """Best fitness against generation-equivalents, as a step plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    if history:
        gens = [e / population for e, _ in history]
        best = [f for _, f in history]
        gens.append(max(gens[-1], summary["evaluations"] / population))
        best.append(best[-1])
        ax.step(gens, best, where="post", color="tab:blue")
    ax.set_xlabel("generation-equivalents (evaluations / population)")
    ax.set_ylabel("best fitness (1000 - distance px)")
    ax.set_title(f"{summary['task']} env {summary['env']} seed {summary['seed']}: "
                 f"{'solved' if summary['solved'] else 'not solved'}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
