"""Newton progress: the callbacks a run reports to, and their terminal form (rich)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from rich.console import Console

from solver.snes import IterationEvent, StageRecord


@dataclass
class Progress:
    """Callbacks for the terminal (rank 0 only); all optional."""

    on_iteration: Callable[[IterationEvent], None] | None = None
    on_stage: Callable[[StageRecord], None] | None = None
    on_message: Callable[[str], None] | None = None


@contextmanager
def terminal_progress(console: Console, enabled: bool = True) -> Iterator[Progress]:
    """Progress callbacks printing to ``console`` (no-ops where not ``enabled``): a live
    status line, one line per stage."""
    if not enabled:
        yield Progress()
        return
    with console.status("setting up") as status:
        def on_iteration(e: IterationEvent) -> None:
            status.update(f"stage {e.stage}  eps_hat {e.eps_hat:.2e}  Newton {e.iteration}  "
                          f"|F| {e.residual_norm:.3e}")

        def on_stage(s: StageRecord) -> None:
            mark = "[green]ok[/green]" if s.converged else "[yellow]retry[/yellow]"
            load = "" if s.load is None else f"  load {s.load:.3g}"
            console.print(f"  stage {s.stage:2d}  eps_hat {s.eps_hat:.2e}  eps_u_hat "
                          f"{s.eps_u_hat:.2e}{load}  {s.iterations:2d} its  "
                          f"|F| {s.residual_norm:.2e}  "
                          f"{mark} {'' if s.converged else s.reason_text}", highlight=False)

        def on_message(text: str) -> None:
            console.print(f"  {text}", highlight=False)

        yield Progress(on_iteration, on_stage, on_message)
