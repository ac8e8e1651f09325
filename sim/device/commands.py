"""The commands a session owner may send, each a handler over its decoded
signals, in one dispatch table built once (``HANDLERS``).

A handler either applies the whole command or raises ``Nack`` naming the
field, and then changes nothing. In local mode only ``LOCAL_MODE_ALLOWED``
run: the stored programme drives the outputs, a host monitors and stops."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from hal import hardware_limits as hw
from hal.catalog import Decoded
from hal.emg_link import stream_problem, suppressor_problem
from hal.program_image import SLOT_COUNT
from hal.protocol import (
    RESET_CONFIRM,
    ConfigState,
    DeviceState,
    EStopSource,
    Mode,
    NackCode,
    NackField,
    Phase,
    SlotState,
)
from hal.safety_config import problems
from sim.device import kernel
from sim.device.data import ChannelState, Signals
from sim.device.kernel import Nack, Setting
from sim.device.transitions import transition

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

# What a host may still send in local mode: it monitors and can stop; every
# command that would drive or reconfigure the outputs is refused.
LOCAL_MODE_ALLOWED = frozenset(
    {
        "CloseSession",
        "ResetEmergencyStop",
        "SelectProgram",
        "ListSlots",
        "SetEmgStream",
        "SetSuppressor",
    }
)


class Commands:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw

    def apply(self, msg: Decoded, now_us: int) -> None:
        handler = HANDLERS.get(msg.name)
        if handler is None:
            raise Nack(NackCode.UNSUPPORTED, NackField.MESSAGE)
        if self.fw.mode is Mode.LOCAL and msg.name not in LOCAL_MODE_ALLOWED:
            # The stored programme drives the outputs: a host monitors and stops.
            raise Nack(NackCode.LOCAL_MODE, NackField.MESSAGE)
        s = msg.signals
        handler(self, s, now_us)
        self.fw.log_event(now_us, msg.name, seq=msg.counter, **dict(s))

    def channel(self, value: float | int) -> ChannelState:
        ch = self.fw.channels.get(int(value))
        if ch is None:
            # detail_channel names the channel the command named, as for any
            # other code (docs/protocol.md): 7 fits its 4 bits.
            raise Nack(NackCode.BAD_CHANNEL, NackField.CHANNEL, int(value))
        return ch

    def set_channel(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        ch = self.channel(s["channel"])
        ranges = fw.profile.ranges
        current, pw, freq = (
            float(s["current_ma"]),
            int(s["pulse_width_us"]),
            float(s["frequency_hz"]),
        )
        if not ranges.current_ok(current):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.CURRENT, ch.channel)
        if not ranges.pulse_width_ok(pw):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.PULSE_WIDTH, ch.channel)
        if not ranges.frequency_ok(freq):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.FREQUENCY, ch.channel)
        kernel.check_setting(ch.safety, fw.state, fw.phase, Setting(current, pw, freq))
        changed = freq != ch.frequency_hz
        ch.target_ma, ch.pulse_width_us, ch.frequency_hz = current, pw, freq
        if changed and ch.next_pulse_us is not None:
            # Keep the train continuous: next pulse one new period after the last.
            if ch.last_pulse_us is None:
                ch.next_pulse_us = fw.outputs.first_pulse(ch, now_us)
            else:
                ch.next_pulse_us = max(ch.last_pulse_us + ch.period_us, now_us)

    def set_ceiling(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        ch = self.channel(s["channel"])
        ceiling = float(s["ceiling_ma"])
        if not 0.0 <= ceiling <= fw.profile.ranges.current.max_ma:
            raise Nack(NackCode.OUT_OF_RANGE, NackField.CEILING, ch.channel)
        kernel.check_ceiling(fw.config, fw.state, ch.channel, ceiling)
        assert fw.config is not None
        if fw.phase.is_standing and ceiling < max(ch.output_ma, ch.target_ma) - kernel.TOLERANCE_MA:
            # Lowering it would cut the output at once, past every stored
            # rate: standing, the demand comes down first (through the slew).
            raise Nack(NackCode.PHASE_RULE, NackField.CEILING, ch.channel)
        config = fw.config.with_ceiling(ch.channel, ceiling)
        found = problems(config, fw.profile.channel_count, fw.profile.ranges.current.max_ma)
        if found:
            raise Nack(NackCode.BAD_VALUE, found[0].field, found[0].channel)
        fw.slots.store_config(config, now_us)

    def set_sequence(self, s: Signals, now_us: int) -> None:
        ch = self.channel(s["channel"])
        offset = int(s["offset_us"])
        if offset not in hw.SEQUENCE_OFFSET_US:
            raise Nack(NackCode.OUT_OF_RANGE, NackField.OFFSET, ch.channel)
        ch.offset_us = offset
        if ch.next_pulse_us is not None:
            ch.next_pulse_us = self.fw.outputs.first_pulse(ch, now_us)

    def arm(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        if int(s["armed"]):
            if fw.state is DeviceState.ESTOP:
                raise Nack(NackCode.ESTOP_LATCHED, NackField.MESSAGE)
            if fw.config_state is not ConfigState.VALID:
                raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
            if fw.state.in_fallback:
                if fw.battery_sit_down:
                    # The pack cannot keep him standing: no take-over.
                    raise Nack(NackCode.BATTERY, NackField.BATTERY)
                # The host takes over where the fallback is, without a jump;
                # upright, a quadriceps below its floor is still on its way
                # to it (at its rise rate: it has not stood).
                # A swing stimulus still fading out of a swing the fallback
                # ended is not taken over: in stance a peroneal is off.
                for ch in fw.channels.values():
                    floor = kernel.stance_floor_ma(ch.safety, fw.phase) if ch.safety else 0.0
                    ch.target_ma = min(max(ch.output_ma, floor), ch.ceiling_ma)
                    if ch.safety is not None and kernel.swing_off(ch.safety.role, fw.phase):
                        ch.target_ma = 0.0
                fw.log_event(now_us, "fallback_taken_over", phase=fw.phase.name)
            elif fw.state is DeviceState.DISARMED:
                fw.outputs.arm_outputs(now_us)
            transition(fw, DeviceState.ARMED, now_us, "Arm")
            return
        if fw.state.in_fallback:
            raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
        if fw.phase.is_standing:
            # Disarming a standing patient drops him: sit down, or e-stop.
            raise Nack(NackCode.PHASE_RULE, NackField.PHASE)
        if fw.state is not DeviceState.ESTOP:
            fw.stops.power_down(DeviceState.DISARMED, now_us)

    def set_phase(self, s: Signals, now_us: int) -> None:
        try:
            new = Phase(int(s["phase"]))
        except ValueError:
            raise Nack(NackCode.BAD_VALUE, NackField.PHASE) from None
        self.fw.phases.change_phase(new, self.fw.outputs.targets(), now_us)

    def reset_estop(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        if int(s["confirm"]) != RESET_CONFIRM:
            raise Nack(NackCode.BAD_VALUE, NackField.CONFIRM)
        if fw.state is not DeviceState.ESTOP:
            raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
        fw.stops.power_down(DeviceState.DISARMED, now_us)
        fw.estop_source, fw.estop_by_owner = EStopSource.UNSPECIFIED, False
        fw.slots.persist_latch(False)

    def set_emg_stream(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        mask, rate = int(s["channel_mask"]), int(s["sample_rate_hz"])
        problem = stream_problem(mask, rate, fw.profile, fw.link_kind)
        if problem is not None:
            fld, reason = problem
            fw.log_event(now_us, "emg_stream_refused", reason=reason)
            if fld == "channels":
                raise Nack(NackCode.BAD_CHANNEL, NackField.EMG_CHANNELS)
            raise Nack(
                NackCode.OUT_OF_RANGE if fld == "rate" else NackCode.BAD_VALUE, NackField.EMG_RATE
            )
        if mask == 0 or rate == 0:
            fw.emg_mask = fw.emg_rate_hz = 0
            return
        fw.emg_mask, fw.emg_rate_hz = mask, rate
        fw.emg_t0_us = now_us
        fw.emg_stream_id += 1
        fw.status.next_timebase_us = now_us  # at once, then every second

    def set_suppressor(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        blank, margin = int(s["blank_us"]), int(s["end_margin_us"])
        problem = suppressor_problem(blank, margin, fw.profile)
        if problem is not None:
            fw.log_event(now_us, "suppressor_refused", reason=problem[1])
            raise Nack(
                NackCode.OUT_OF_RANGE,
                NackField.BLANK if problem[0] == "blank" else NackField.END_MARGIN,
            )
        fw.suppressor_blank_us, fw.suppressor_end_margin_us = blank, margin
        fw.suppressor_enabled = bool(s["enabled"])

    def store_begin(self, s: Signals, now_us: int) -> None:
        self.fw.slots.begin(s)

    def store_write(self, s: Signals, now_us: int) -> None:
        self.fw.slots.write(s)

    def store_commit(self, s: Signals, now_us: int) -> None:
        self.fw.slots.commit(s, now_us)

    def select_program(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        slot, mode = int(s["slot"]), Mode(int(s["mode"]))
        if mode is Mode.LOCAL and not 1 <= slot <= SLOT_COUNT:
            raise Nack(NackCode.BAD_VALUE, NackField.SLOT)
        fw.local.seated()
        if mode is Mode.REMOTE:
            if fw.mode is Mode.LOCAL:
                fw.stops.power_down(DeviceState.DISARMED, now_us)
                fw.mode, fw.executor = Mode.REMOTE, None
                fw.slots.persist_selection()
                fw.log_event(now_us, "remote_mode")
            return
        if fw.config_state is not ConfigState.VALID:
            raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
        state, image, problem = fw.slots.slot_image(slot)
        if state is SlotState.EMPTY:
            raise Nack(NackCode.STORE_ERROR, NackField.SLOT)
        if image is None or problem is not None:
            assert problem is not None
            fw.log_event(now_us, "select_refused", slot=slot, state=state.name, why=str(problem))
            raise Nack(NackCode.STORE_ERROR, problem.field, problem.channel)
        fw.local.enter(slot, image, now_us)
        fw.slots.persist_selection()
        if fw.state is DeviceState.DISARMED:
            # Selected by a host, seated: ready for the run button.
            fw.outputs.arm_outputs(now_us)

    def list_slots(self, s: Signals, now_us: int) -> None:
        wanted = int(s["slot"])
        if not 0 <= wanted <= SLOT_COUNT:
            raise Nack(NackCode.BAD_VALUE, NackField.SLOT)
        for slot in range(1, SLOT_COUNT + 1) if wanted == 0 else (wanted,):
            self.fw.sessions.after_ack.extend(self.fw.slots.slot_frames(slot))

    def close_session(self, s: Signals, now_us: int) -> None:
        # Ended once its ack is sealed (``Sessions.command``), so the host can read it.
        self.fw.sessions.closing = True


Handler = Callable[[Commands, Signals, int], None]

# Built once, at import: the command's name in the catalog -> its handler.
HANDLERS: dict[str, Handler] = {
    "SetChannel": Commands.set_channel,
    "SetCeiling": Commands.set_ceiling,
    "SetSequence": Commands.set_sequence,
    "Arm": Commands.arm,
    "SetPhase": Commands.set_phase,
    "ResetEmergencyStop": Commands.reset_estop,
    "SetEmgStream": Commands.set_emg_stream,
    "SetSuppressor": Commands.set_suppressor,
    "StoreBegin": Commands.store_begin,
    "StoreWrite": Commands.store_write,
    "StoreCommit": Commands.store_commit,
    "SelectProgram": Commands.select_program,
    "ListSlots": Commands.list_slots,
    "CloseSession": Commands.close_session,
}
