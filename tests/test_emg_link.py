"""EMG over the stimulator link: the bandwidth rule, the sample coding, the
suppressor settings, the host assembler's handling of loss, reordering and
garbage, and the whole path through a pty to a device in another process,
scored against the device's own ground truth."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from control.emg_gating import GatingSettings
from control.emg_monitor import EmgMonitor, MWaveFeature
from hal.can_transport import CanFrameTransport
from hal.catalog import Decoded, load_catalog
from hal.emg_link import (
    INVALID_COUNT,
    LinkEmgAssembler,
    emg_budget_samples_per_s,
    from_count,
    stream_problem,
    suppressor_problem,
    to_counts,
)
from hal.profile import default_hardware_profile
from hal.protocol import NackCode, NackField
from hal.streams import FdStream
from hal.transport import FrameTransport, SerialFrameTransport
from sim.device_runner import DeviceRunner
from sim.plant.emg import load_emg
from sim.pty_link import open_pty
from sim.slcan_adapter import SlcanAdapterTransport
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.limits import LimitError
from tests.backends import device_process
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config

PROFILE = default_hardware_profile()
catalog = load_catalog()


def with_link(**link: int):  # type: ignore[no-untyped-def]
    return PROFILE.model_copy(update={"link": PROFILE.link.model_copy(update=link)})


# ----------------------------------------------------------------- rules
def test_budget_per_link() -> None:
    assert emg_budget_samples_per_s(with_link(serial_baudrate=115200), "serial") == pytest.approx(
        640
    )
    assert emg_budget_samples_per_s(with_link(serial_baudrate=1000000), "serial") == pytest.approx(
        5555.6, abs=1
    )
    assert emg_budget_samples_per_s(with_link(can_bitrate=500000), "can") == pytest.approx(
        3703.7, abs=1
    )


@pytest.mark.parametrize(
    ("mask", "rate", "link", "kind", "field"),
    [
        (0b1, 2500, {"can_bitrate": 500000}, "can", None),
        (0b11, 2500, {"can_bitrate": 500000}, "can", "bandwidth"),
        (0b11, 2500, {"serial_baudrate": 1000000}, "serial", None),
        (0b1, 1000, {"serial_baudrate": 115200}, "serial", "bandwidth"),
        (0b1, 3000, {"serial_baudrate": 1000000}, "serial", "rate"),
        (0b1, 10000, {"serial_baudrate": 1000000}, "serial", "rate"),
        (0b1, 500, {"serial_baudrate": 1000000}, "serial", "rate"),
        (0b1000000, 1000, {"serial_baudrate": 1000000}, "serial", "channels"),
        (0, 2500, {"serial_baudrate": 115200}, "serial", None),  # off is always fine
    ],
)
def test_stream_rule(mask: int, rate: int, link: dict[str, int], kind: str, field: str) -> None:
    problem = stream_problem(mask, rate, with_link(**link), kind)  # type: ignore[arg-type]
    assert (problem[0] if problem else None) == field


def test_a_device_behind_an_slcan_adapter_keeps_the_can_bus_s_emg_budget() -> None:
    """The device's own check of an EMG stream (the third place a limit is
    enforced) uses the link it is on: a device reached through an SLCAN
    adapter is on a CAN bus, so it refuses what only a serial line could
    carry (it took the serial budget before stop 38: its transport was not
    python-can's)."""
    profile = with_link(can_bitrate=500000, serial_baudrate=1000000)
    # A request the serial line carries and the bus does not (asserted, so
    # this test cannot pass by asking for nothing).
    mask, rate = 0b11, 2500
    assert stream_problem(mask, rate, profile, "serial") is None
    assert stream_problem(mask, rate, profile, "can") is not None
    ptys = [open_pty(), open_pty()]
    bus = can.Bus(interface="virtual", channel="slcan-kind", receive_own_messages=False)
    transports: dict[str, FrameTransport] = {
        "serial": SerialFrameTransport(FdStream(ptys[0].master_fd)),
        "can": SlcanAdapterTransport(FdStream(ptys[1].master_fd)),
        "can-virtual": CanFrameTransport(bus),
    }
    try:
        for name, transport in transports.items():
            d = Driver()
            d.fw = DeviceRunner(transport, profile).firmware
            d.connect_and_arm()
            nack = d.cmd("SetEmgStream", channel_mask=mask, sample_rate_hz=rate)
            if name == "serial":
                assert nack is NackCode.ACK, (name, d.last_field)
            else:
                assert nack is not NackCode.ACK, name
                assert d.last_field is NackField.EMG_RATE, (name, d.last_field)
    finally:
        for t in transports.values():
            t.close()


@pytest.mark.parametrize(
    ("blank", "margin", "field"),
    [
        (1000, 1450, None),
        (400, 1450, "blank"),
        (499, 1450, "blank"),
        (6000, 1450, "blank"),
        (1000, 400, "end_margin"),
        (5000, 5000, None),
        (5000, 5001, "end_margin"),
    ],
)
def test_suppressor_rule(blank: int, margin: int, field: str | None) -> None:
    problem = suppressor_problem(blank, margin, PROFILE)
    assert (problem[0] if problem else None) == field


def test_sample_coding_round_trip_and_invalid_marker() -> None:
    values = np.array([0.0, 0.002, -0.004, 5.0, -65.534, 65.534, 70.0, -70.0, np.nan, np.inf])
    counts = to_counts(values)
    assert counts[:6] == [0, 1, -2, 2500, -32767, 32767]
    assert counts[6:] == [INVALID_COUNT] * 4  # clipped or not a number: never a value
    assert math.isnan(from_count(INVALID_COUNT))
    assert from_count(2500) == pytest.approx(5.0)


# --------------------------------------------------------------- firmware
def test_device_refuses_streams_and_suppressor_settings_on_its_own() -> None:
    d = Driver()
    d.connect_and_arm()
    # 115200 baud default profile: no EMG stream fits
    assert d.cmd("SetEmgStream", channel_mask=1, sample_rate_hz=1000) is NackCode.BAD_VALUE
    assert d.last_field is NackField.EMG_RATE
    assert d.cmd("SetEmgStream", channel_mask=1, sample_rate_hz=3000) is NackCode.OUT_OF_RANGE
    assert d.cmd("SetEmgStream", channel_mask=0x80, sample_rate_hz=1000) is NackCode.BAD_CHANNEL
    assert d.last_field is NackField.EMG_CHANNELS
    assert d.fw.emg_mask == 0
    assert d.cmd("SetSuppressor", blank_us=300, end_margin_us=1450, enabled=1) is (
        NackCode.OUT_OF_RANGE
    )
    assert d.last_field is NackField.BLANK
    assert d.cmd("SetSuppressor", blank_us=1000, end_margin_us=9500, enabled=1) is (
        NackCode.OUT_OF_RANGE
    )
    assert d.last_field is NackField.END_MARGIN
    assert (d.fw.suppressor_blank_us, d.fw.suppressor_end_margin_us) == (1000, 1450)
    assert d.cmd("SetSuppressor", blank_us=1200, end_margin_us=2000, enabled=1) is NackCode.ACK
    out = d.advance(200_000)
    reports = [dict(t.signals) for t in out if t.name == "SuppressorStatus"]
    assert reports and reports[-1] == {"blank_us": 1200, "end_margin_us": 2000, "enabled": 1}


def test_stream_timebase_repeats_and_a_new_session_stops_it() -> None:
    d = Driver()
    d.fw.profile = with_link(serial_baudrate=1000000)
    d.connect_and_arm()
    d.advance(5000)
    t_start = d.now_us
    assert d.cmd("SetEmgStream", channel_mask=1, sample_rate_hz=2500) is NackCode.ACK
    out = d.advance(2_500_000)
    bases = [t.signals for t in out if t.name == "EmgTimebase"]
    assert len(bases) == 3  # at once, then every second
    assert all(b["stream_t0_us"] == t_start and b["sample_rate_hz"] == 2500 for b in bases)
    d.cmd("Arm", armed=0)
    assert d.cmd("CloseSession", reason=0) is NackCode.ACK
    d.open_session(nonce=2)
    assert d.fw.emg_mask == 0
    assert not [t for t in d.advance(1_500_000) if t.name == "EmgTimebase"]


# -------------------------------------------------------------- assembler
def samples_msg(channel: int, index: int, s0: int, s1: int, counter: int = 0) -> Decoded:
    return Decoded(
        "EmgSamples",
        catalog.frame_id("EmgSamples"),
        counter,
        {"channel": channel, "sample_index": index % 8192, "sample0": s0, "sample1": s1},
    )


def timebase_msg(t0_us: int, rate: int, mask: int) -> Decoded:
    return Decoded(
        "EmgTimebase",
        catalog.frame_id("EmgTimebase"),
        0,
        {"stream_t0_us": t0_us, "sample_rate_hz": rate, "channel_mask": mask},
    )


RATE = 2500


def assemble(frames: list[int], t0_us: int = 7_000_000, n_total: int | None = None):  # type: ignore[no-untyped-def]
    """Frames by number k (samples 2k, 2k+1 = counts 2k, 2k+1), each arriving
    at the host when it was taken plus 3 ms."""
    asm = LinkEmgAssembler(lambda t: t, block_samples=50)
    asm.expect(1, RATE, started_ns=0)
    asm.on_message(timebase_msg(t0_us, RATE, 1), 0)
    for k in frames:
        rx_ns = int((2 * k / RATE + 0.003) * 1e9)
        asm.on_message(samples_msg(1, 2 * k, (2 * k) % 30000, (2 * k + 1) % 30000), rx_ns)
    asm.close()
    return asm, list(asm.blocks(timeout_s=0.01))


def test_blocks_are_stamped_from_the_timebase_across_index_wraps() -> None:
    n = 20_000  # 40 000 samples: the 13-bit index wraps four times
    asm, blocks = assemble(list(range(n)))
    assert not asm.counters
    assert sum(b.samples_mv.size for b in blocks) == 2 * n
    for b in blocks:
        first = round((b.t0_s - 7.0) * RATE)
        assert b.samples_mv[0] == pytest.approx(from_count(first % 30000))


@given(st.sets(st.integers(0, 2999), max_size=300))
def test_lost_frames_are_counted_and_later_blocks_keep_their_time(lost: set[int]) -> None:
    kept = [k for k in range(3000) if k not in lost]
    asm, blocks = assemble(kept)
    lost_inside = len([k for k in lost if kept and kept[0] < k < kept[-1]])
    assert asm.counters["lost_frames"] == lost_inside
    got = {}
    for b in blocks:
        first = round((b.t0_s - 7.0) * RATE)
        assert abs((b.t0_s - 7.0) * RATE - first) < 1e-6
        for i, v in enumerate(b.samples_mv):
            got[first + i] = v
    assert set(got) == {2 * k + j for k in kept for j in (0, 1)}
    assert all(v == pytest.approx(from_count(i % 30000)) for i, v in got.items())


def test_duplicates_garbage_and_early_samples_are_counted_not_passed_on() -> None:
    asm = LinkEmgAssembler(lambda t: t, block_samples=4)
    asm.expect(0b1, RATE, started_ns=0)
    asm.on_message(samples_msg(1, 0, 1, 2), 1000)  # before the timebase
    asm.on_message(timebase_msg(0, RATE, 0b11), 1000)  # not the stream asked for
    asm.on_message(timebase_msg(0, RATE, 0b1), 1000)
    asm.on_message(samples_msg(1, 0, 1, 2), 1_000_000)
    asm.on_message(samples_msg(1, 0, 1, 2), 1_000_000)  # duplicate
    asm.on_message(samples_msg(2, 2, 1, 2), 1_000_000)  # channel not streamed
    asm.on_message(samples_msg(1, 2, INVALID_COUNT, 5), 1_800_000)
    asm.close()
    blocks = list(asm.blocks(timeout_s=0.01))
    assert asm.counters == {
        "no_timebase": 1,
        "timebase_mismatch": 1,
        "out_of_order": 1,
        "unexpected_channel": 1,
        "invalid_samples": 1,
    }
    values = np.concatenate([b.samples_mv for b in blocks])
    assert values.size == 4 and math.isnan(values[2])


def test_a_subscriber_that_raises_is_counted_and_the_others_still_get_features(
    caplog: pytest.LogCaptureFixture,
) -> None:
    monitor = EmgMonitor(10_000, GatingSettings())
    got: list[MWaveFeature] = []

    def broken(_f: MWaveFeature) -> None:
        raise RuntimeError("console went away")

    monitor.subscribe(broken)
    monitor.subscribe(got.append)
    fs = 10_000
    sig = np.random.default_rng(0).normal(0, 0.02, fs)
    for k in range(10):
        i = k * 500
        sig[i : i + 10] = 0.0
        sig[i + 60 : i + 100] += np.sin(np.linspace(0, 2 * np.pi, 40))
        monitor.add_pulse(1, k * 0.05)
    from hal.emg_source import EmgBlock

    monitor.add_block(EmgBlock(1, 0.0, fs, sig))
    with caplog.at_level(logging.ERROR, logger="control.emg_monitor"):
        out = monitor.poll()
    assert out and got == out
    assert monitor.counters["subscriber_errors"] == len(out)
    # Seen, not only counted: one traceback for the burst, not one per feature.
    [logged] = caplog.records
    assert "M-wave subscriber failed" in logged.getMessage() and logged.exc_info


# ------------------------------------------------------------- end to end
# Alone (the exclusive phase): the device process samples EMG on its real
# clock, and beside a busy second worker its first M-wave windows were cut
# by late ticks (errors of 15-98 % on one pulse in 3 loaded runs here).
@pytest.mark.slow
@pytest.mark.exclusive
def test_emg_through_a_pty_from_a_device_process_matches_its_ground_truth(
    tmp_path: Path,
) -> None:
    """Device (muscle on every channel) in another process, host here: 22 Hz
    on channel 1, EMG at 2.5 kHz over the pty, gated on the device's pulse
    reports, PTP scored against the device's own mwave_truth log."""
    profile_path = tmp_path / "fast-serial.yaml"
    data = yaml.safe_load(Path("configs/hardware/mizrahi-6ch.yaml").read_text())
    data["link"]["serial_baudrate"] = 1000000
    profile_path.write_text(yaml.safe_dump(data))
    profile = with_link(serial_baudrate=1000000)
    log = tmp_path / "device.jsonl"
    args = ("--serial", "pty", "--plant", "--profile", str(profile_path), "--log", str(log))
    with device_process(*args) as address, StimulatorClient.open(address, profile) as stim:
        with pytest.raises(LimitError, match="exceeds"):
            stim.set_emg_stream([1, 2, 3], 2500)  # refused on the host: nothing sent
        monitor = EmgMonitor(RATE, GatingSettings(nominal_period_ms=1000 / 22))
        stim.on_pulse(lambda e: pulses.append(e))
        pulses: list = []  # type: ignore[type-arg]
        stim.write_safety_config(standard_config())
        stim.set_ceiling(1, 200)
        stim.arm()
        stim.set_suppressor(1000, 1450)
        stim.set_emg_stream([1], RATE)
        stim.set_channel(1, current_ma=150, pulse_width_us=300, frequency_hz=22)
        features: list[MWaveFeature] = []
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            while pulses:
                e = pulses.pop(0)
                monitor.add_pulse(e.channel, e.device_time_us / 1e6)
            for block in stim.emg.drain():
                monitor.add_block(block)
            features.extend(monitor.poll())
            time.sleep(0.01)
        assert stim.suppressor_report == {"blank_us": 1000, "end_margin_us": 1450, "enabled": 1}
        assert not stim.emg.counters, stim.emg.counters
    truth = {}
    for line in log.read_text().splitlines():
        entry = json.loads(line)
        if entry["event"] == "mwave_truth":
            truth[entry["t_us"]] = entry["ptp_mv"]
    scored = [
        abs(f.ptp_mv - truth[round(f.t_s * 1e6)]) / truth[round(f.t_s * 1e6)]
        for f in features
        if f.valid and round(f.t_s * 1e6) in truth
    ]
    assert len(scored) >= 70  # ~4 s at 22 Hz
    assert np.median(scored) <= 0.05
    # Each M-wave within 10 % of its truth, or within what the plant's own
    # noise adds to a peak-to-peak (6 sigma: a max and a min of ~100 noisy
    # samples). The first pulse comes while the output slews up from 0 mA:
    # a 0.25 mV M-wave measured 0.31 mV in 3 of 5 runs here, 18 % off
    # from 20 uV RMS of noise, not from the gate.
    noise_ptp_mv = 6 * load_emg().noise_uv_rms / 1000
    worst = [
        (f.t_s, f.ptp_mv, truth[round(f.t_s * 1e6)])
        for f in features
        if f.valid
        and round(f.t_s * 1e6) in truth
        and abs(f.ptp_mv - truth[round(f.t_s * 1e6)])
        > max(0.10 * truth[round(f.t_s * 1e6)], noise_ptp_mv)
    ]
    assert not worst, worst
    assert any(f.fatigue_index is not None for f in features)


def test_the_host_loop_publishes_m_wave_features_at_the_pulse_rate(tmp_path: Path) -> None:
    """Device and host loop in separate processes: standing up streams the
    left quadriceps' EMG and the loop publishes one feature per pulse."""
    from tests.walker_session import Session

    session = Session(
        tmp_path, device_args=("--plant",), host_args=("--emg", "1"), baudrate=1000000
    )
    try:
        session.send(cmd="press", handle="right", control="run")
        session.transition("STANCE")
        start = len(session.seen)
        session.wait(
            lambda m: (
                m["type"] == "mwave"
                and sum(x["type"] == "mwave" and x["valid"] for x in session.seen[start:]) >= 30
            ),
            timeout=10,
            since=start,
        )
        waves = [m for m in session.seen[start:] if m["type"] == "mwave"]
        valid = [m for m in waves if m["valid"]]
        times = np.array([m["t_s"] for m in valid])
        assert np.median(np.diff(times)) == pytest.approx(0.05, abs=0.002)  # 20 Hz
        assert all(m["channel"] == 1 and m["ptp_mv"] > 0.1 for m in valid)
        assert any(m["fatigue_index"] is not None for m in valid)
    finally:
        session.close()
