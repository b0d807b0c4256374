"""The training progress bar: the share done of whichever budget, steps or wall clock, ends the run first."""

from __future__ import annotations

import time
from typing import Callable, Dict, Optional

#: A step budget this large is no budget: the run ends on its wall clock (``savo ablate --minutes`` alone).
NO_STEP_LIMIT = 10 ** 9
REDRAW_S = 0.2  # the bar redraws at most this often (steps of tiny models take milliseconds)


class TrainingBar:
    """A tqdm bar in per cent of the budget that binds first: ``max(step / steps, elapsed / max_seconds)``.

    The text after the bar says where the run stands on both: ``step 1203/2000`` (or ``step 1203`` without a step
    budget), ``516/1200 s`` with a wall-clock budget, the step rate since the start, and the losses
    handed to :meth:`losses`. ``first_step`` is where this process started (a resumed run's step), so the
    rate counts this process's steps only, as the time budget counts its seconds.
    """

    def __init__(self, desc: str, steps: int, first_step: int, max_seconds: Optional[float], enabled: bool,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        from tqdm import tqdm

        self.steps, self.first_step, self.max_seconds = steps, first_step, max_seconds
        self.clock, self.t0 = clock, clock()
        self.step = first_step
        self._losses: Dict[str, str] = {}
        self._shown = -float("inf")  # when the bar was last drawn (it redraws at most every REDRAW_S)
        self._bar = tqdm(total=100, initial=self.percent(first_step, 0.0), disable=not enabled, desc=desc,
                         bar_format="{desc}: {percentage:3.0f}%|{bar}| {unit}", dynamic_ncols=True)
        self._show()

    def percent(self, step: int, elapsed: float) -> int:
        """The whole per cent done of the budget that binds first (0–100)."""
        share = step / self.steps if self.steps < NO_STEP_LIMIT else 0.0
        if self.max_seconds is not None:
            share = max(share, elapsed / self.max_seconds)
        return int(min(share, 1.0) * 100)

    def describe(self, step: int, elapsed: float) -> str:
        """The text after the bar: steps, seconds of the time budget, the rate, the losses."""
        parts = [f"step {step}/{self.steps}" if self.steps < NO_STEP_LIMIT else f"step {step}"]
        if self.max_seconds is not None:
            parts.append(f"{elapsed:.0f}/{self.max_seconds:.0f} s")
        if elapsed > 0 and step > self.first_step:
            parts.append(f"{(step - self.first_step) / elapsed:.2f} step/s")
        parts += [f"{k}={v}" for k, v in self._losses.items()]
        return ", ".join(parts)

    def update(self, step: int) -> None:
        """Step ``step`` is done."""
        self.step = step
        self._show()

    def losses(self, values: Dict[str, float]) -> None:
        """The loss values the text after the bar shows from now on."""
        self._losses = {k: f"{v:.3g}" for k, v in values.items()}
        self._show()

    def _show(self, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._shown < REDRAW_S:
            return
        self._shown, elapsed = now, now - self.t0
        self._bar.n = self.percent(self.step, elapsed)
        self._bar.unit = self.describe(self.step, elapsed)  # the text after the bar (tqdm's postfix adds ", ")
        self._bar.refresh()

    def close(self) -> None:
        """Draw the last state and close the bar."""
        self._show(force=True)
        self._bar.close()
