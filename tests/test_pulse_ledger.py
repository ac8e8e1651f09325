"""The device's pulse reports into the loop (control.pulse_ledger): drained
once, in order, and each M-wave read against its own pulse's current."""

from __future__ import annotations

from dataclasses import dataclass

from control.pulse_ledger import PULSES_KEPT, PulseLedger


@dataclass(frozen=True)
class Pulse:
    channel: int
    device_time_us: int
    current_ma: float


def test_pulses_are_drained_once_in_order() -> None:
    ledger = PulseLedger()
    for k in range(3):
        ledger.on_pulse(Pulse(1 + k % 2, 50_000 * k, 40.0 + k))
    assert ledger.drain() == [(1, 0.0), (2, 0.05), (1, 0.1)]
    assert ledger.drain() == []


def test_an_m_wave_is_read_against_its_own_pulses_current() -> None:
    ledger = PulseLedger()
    for k in range(PULSES_KEPT + 5):
        ledger.on_pulse(Pulse(1, 50_000 * k, float(k)))
    ledger.drain()
    assert ledger.current_ma(1, 0.05 * (PULSES_KEPT + 4)) == PULSES_KEPT + 4
    assert ledger.current_ma(1, 0.05 * 10) == 10.0
    assert ledger.current_ma(1, 0.0) is None, "older than the pulses kept"
    assert ledger.current_ma(1, 0.051) is None, "no pulse then"
    assert ledger.current_ma(2, 0.05) is None, "another channel's"


def test_a_pulse_not_yet_drained_has_no_current() -> None:
    ledger = PulseLedger()
    ledger.on_pulse(Pulse(1, 0, 30.0))
    assert ledger.current_ma(1, 0.0) is None
    ledger.drain()
    assert ledger.current_ma(1, 0.0) == 30.0
