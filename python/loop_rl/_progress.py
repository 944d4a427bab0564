"""train()'s default progress: a tqdm bar (tqdm.auto, so notebooks get theirs) when tqdm is
installed, else a line per evaluation on stderr."""

from __future__ import annotations

import sys
from typing import Callable, Optional


class Callbacks:
    """What Rust calls: ``progress(step)`` a few times a second, ``evaluated(step, metrics)``
    after each metrics row."""

    def __init__(
        self, show: bool, on_eval: Optional[Callable[[int, dict], None]], title: str
    ) -> None:
        self.on_eval = on_eval
        self.bar = None
        self.show = show
        self.title = title
        self.last = 0

    def begin(self, first_step: int, total: int) -> None:
        """The run starts at ``first_step`` (a resumed run's checkpoint) of ``total``."""
        self.last = first_step
        if self.show:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(
                    total=total, initial=first_step, desc=self.title, unit="step", dynamic_ncols=True
                )
        if self.show and self.bar is None:
            print(f"{self.title}: {total} steps", file=sys.stderr, flush=True)

    def progress(self, step: int) -> None:
        if self.bar is not None and step > self.last:
            self.bar.update(step - self.last)
            self.last = step

    def evaluated(self, step: int, metrics: dict) -> None:
        self.progress(step)
        mean, std = metrics.get("eval_return"), metrics.get("eval_return_std")
        if self.bar is not None:
            self.bar.set_postfix_str(f"eval {mean:.1f} ± {std:.1f}")
        elif self.show:
            print(f"eval at step {step}: return {mean:.2f} ± {std:.2f}", file=sys.stderr, flush=True)
        if self.on_eval is not None:
            self.on_eval(step, metrics)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
