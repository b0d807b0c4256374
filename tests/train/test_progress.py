"""The training bar: per cent of whichever budget ends the run first, and what its postfix says."""

from savo.train.progress import NO_STEP_LIMIT, TrainingBar


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def bar(steps, first_step=0, max_seconds=None):
    clock = Clock()
    return TrainingBar("train x", steps, first_step, max_seconds, enabled=False, clock=clock), clock


def test_a_step_budget_alone_counts_steps():
    b, clock = bar(2000)
    clock.now += 50.0
    b.update(500)
    assert b.percent(500, 50.0) == 25
    assert b.describe(500, 50.0) == "step 500/2000, 10.00 step/s"


def test_the_budget_that_ends_first_sets_the_share():
    b, _ = bar(2000, max_seconds=1200.0)
    assert b.percent(500, 600.0) == 50   # the clock is half spent, the steps a quarter
    assert b.percent(1800, 600.0) == 90  # the steps are nine tenths spent
    assert b.percent(2500, 2000.0) == 100
    assert b.describe(500, 600.0) == "step 500/2000, 600/1200 s, 0.83 step/s"


def test_a_wall_clock_run_without_a_step_budget_shows_its_step_count_only():
    b, _ = bar(NO_STEP_LIMIT, max_seconds=1200.0)
    assert b.percent(10 ** 6, 300.0) == 25
    assert b.describe(240, 120.0) == "step 240, 120/1200 s, 2.00 step/s"


def test_a_resumed_run_rates_only_this_process_steps_and_shows_the_losses():
    b, _ = bar(3000, first_step=1000)
    assert b.percent(1000, 0.0) == 33
    b.losses({"total": 0.123456, "critic": -1.5})
    assert b.describe(1500, 100.0) == "step 1500/3000, 5.00 step/s, total=0.123, critic=-1.5"
