"""The on-board benchmarks time the stage they name (a tick timed in the wrong stage went
unnoticed once: the stage-3 row was a stage-1 tick)."""

import numpy as np
import pytest

from quadrecover.onboard.bench import stack_in_stage


@pytest.mark.parametrize("stage", [0, 1, 3])
def test_bench_stack_is_in_the_stage_it_times(stage):
    stack, _ = stack_in_stage(stage, np.random.default_rng(0))
    assert int(stack.stage) == stage
    assert stack.launch.launched == (stage > 0)
