"""Issue 26: the walker's handle load cells feed the standing controller's
target forward: what the walker does not carry, on this leg's share of it
(from the handles' difference), against what the set-up assumed."""

from __future__ import annotations

import pytest

from control.standing import GRAVITY, NominalLeg, SensorFrame, StandingController
from tests.standing_leg import MODEL, controller
from tests.standing_leg import stand as _stand

WEIGHT = 70.0 * GRAVITY


def _controller() -> StandingController:
    return controller(["handle_load"])


def test_the_handles_carrying_less_raise_the_legs_target() -> None:
    c = _controller()
    nominal = c.nominal_target_n
    half = WEIGHT * 0.4 / 2  # the set-up's walker share, even on both handles
    assert _stand(c, 0.0, 2.0, SensorFrame(handle_n=half, other_handle_n=half)) == pytest.approx(
        nominal, rel=1e-3
    )
    # The arms take 30 % of the weight instead of 40 %: the legs carry more.
    less = WEIGHT * 0.3 / 2
    target = _stand(c, 2.0, 4.0, SensorFrame(handle_n=less, other_handle_n=less))
    assert target == pytest.approx(nominal * 0.7 / 0.6, rel=0.01)
    # A lean onto this side's handle (and leg): this leg's share grows.
    lean = _stand(c, 4.0, 6.0, SensorFrame(handle_n=1.2 * half, other_handle_n=0.8 * half))
    assert lean > nominal * 1.1


def test_a_lost_handle_reading_leaks_back_to_the_set_up_without_a_step() -> None:
    c = _controller()
    less = WEIGHT * 0.3 / 2
    raised = _stand(c, 0.0, 2.0, SensorFrame(handle_n=less, other_handle_n=less))
    before = c.target_n
    c.step(2.0, SensorFrame())
    assert c.target_n == pytest.approx(before, rel=0.02), "no step when the reading goes"
    later = _stand(c, 2.05, 30.0, SensorFrame())
    assert raised > later and later == pytest.approx(c.nominal_target_n, rel=0.02)


def test_the_load_feed_forward_needs_the_body_mass() -> None:
    with pytest.raises(ValueError, match="body mass"):
        StandingController(
            MODEL, NominalLeg.measured(150.0), 220.0, "feedforward_feedback", ["handle_load"]
        )


def test_the_arms_pushing_harder_never_lower_a_legs_target() -> None:
    """When a knee gives, the arms push: the handles then carry more, which
    read as a lighter leg took force away from the knee that was going (a
    headline patient fell at 7.5 s, stop 33). The handles raise a target,
    never lower it below the set-up's."""
    c = _controller()
    nominal = c.nominal_target_n
    push = WEIGHT * 0.7 / 2  # the arms take 70 % of the weight, both handles
    assert _stand(c, 0.0, 2.0, SensorFrame(handle_n=push, other_handle_n=push)) == pytest.approx(
        nominal, rel=1e-3
    )
    # Pushing on the other side's handle: this leg's share, read from the
    # difference, falls; still no less than the set-up's target.
    half = WEIGHT * 0.4 / 2
    side = _stand(c, 2.0, 4.0, SensorFrame(handle_n=0.6 * half, other_handle_n=1.4 * half))
    assert side >= nominal * (1 - 1e-3)
