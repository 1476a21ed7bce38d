"""The components' compiled vectors: named slots that tile them, and the compiled views of
each slot equal to the ones Python makes (docs/ARCHITECTURE.md)."""

import numpy as np
import pytest

from quadrecover.onboard.tick import STACK, stack_parts
from quadrecover.statevec import shapes, slots, views
from quadrecover.world.world import WORLD, world_parts


def test_slots_lay_out_named_slots_one_after_the_other():
    L = slots("test layout", a=1, b=3, c=(2, 4), d=1)
    assert (L.a, L.b, L.c, L.d, L.size) == (0, 1, 4, 12, 13)
    v = views(L, np.arange(13.0))
    assert v["b"].tolist() == [1.0, 2.0, 3.0] and v["c"].shape == (2, 4) and v["d"].tolist() == [12.0]


@pytest.mark.parametrize("bad", [0, -1, 2.0, (2, 0), (1, 2, 3), ()])
def test_slots_refuse_a_slot_that_is_not_a_positive_size(bad):
    with pytest.raises(ValueError, match="slot x"):
        slots("bad layout", x=bad)


def test_slots_reserve_size_and_views_check_the_length():
    with pytest.raises(ValueError, match="reserved"):
        slots("bad layout", size=1)
    with pytest.raises(ValueError, match="13 floats"):
        views(slots("test layout", a=13), np.zeros(12))


@pytest.mark.parametrize("layout, parts", [(STACK, stack_parts), (WORLD, world_parts)])
def test_compiled_views_are_the_layout_slots(layout, parts):
    """Each kernel's ``*_parts`` (written out by hand for numba) gives every slot of the
    layout, in order, over the right floats and with the right shape."""
    b = np.arange(layout.size, dtype=float)
    compiled = parts(b)
    expected = views(layout, b)
    assert list(compiled._fields) == list(expected)
    for name, arr in zip(compiled._fields, compiled):
        assert arr.shape == expected[name].shape, name
        assert np.shares_memory(arr, b) and np.array_equal(arr, expected[name]), name
    sizes = [int(np.prod(s)) for s in shapes(layout).values()]
    assert sum(sizes) == layout.size


def test_the_stack_and_the_world_keep_their_parts_state_in_their_own_vector():
    from quadrecover.onboard.stack import OnboardConfig, OnboardStack
    from quadrecover.vehicle import load_vehicle
    from quadrecover.world.scenario import throw_for_index
    from quadrecover.world.world import World, default_sensors

    stack = OnboardStack(load_vehicle(), OnboardConfig.load())
    for arr in (stack.attitude.st, stack.launch.buf, stack.height.pp, stack.supervisor.tr):
        assert np.shares_memory(arr, stack.kernel)
    imu, rangefinder = default_sensors()
    bias = imu.gyro_bias
    world = World(
        throw_for_index("outdoor", 0, 0), load_vehicle(), [imu, rangefinder], np.random.default_rng(0)
    )
    assert world.flies_compiled is False  # held in the hand
    assert np.shares_memory(imu.st, world.kernel) and np.shares_memory(rangefinder.uniforms, world.kernel)
    assert not np.array_equal(imu.gyro_bias, bias)  # drawn at add_sensor, into the world's vector


def test_slot_view_is_a_view_of_the_slot_and_only_of_float64_vectors():
    """``statevec.slot_view``: the compiled parts' non-owning views write the slot's floats."""
    from numba import njit
    from numba.core.errors import TypingError

    from quadrecover.statevec import slot_view

    @njit
    def fill(vec):
        block = slot_view(vec, 2, (2, 3))
        block[1, 2] = -1.0
        slot_view(vec, 0, 1)[0] = 5.0
        return block.sum()

    vec = np.arange(10.0)
    assert fill(vec) == 2 + 3 + 4 + 5 + 6 - 1
    assert vec.tolist() == [5.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -1.0, 8.0, 9.0]
    with pytest.raises(TypingError):
        fill(np.arange(10.0, dtype=np.float32))
